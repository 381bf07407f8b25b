from setuptools import find_packages, setup

package_name = 'tvc_campaign'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'pyyaml', 'numba', 'pyarrow',
                      'dask[distributed]', 'tqdm', 'threadpoolctl'],
    zip_safe=True,
    maintainer='tvc-hil developers',
    maintainer_email='dev@tvc-hil.invalid',
    description='Dispersion campaigns of tvc-hil: the controllers against many drawn plants.',
    license='Apache-2.0',
    entry_points={
        'tvc.verbs': [
            'campaign = tvc_campaign.cli:verb_campaign',
        ],
    },
)

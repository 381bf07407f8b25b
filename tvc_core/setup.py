from glob import glob

from setuptools import find_packages, setup

package_name = 'tvc_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed', 'msg_defs/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools', 'numpy', 'pyyaml', 'matplotlib', 'mcap',
                      'mcap-ros2-support'],
    zip_safe=True,
    maintainer='tvc-hil developers',
    maintainer_email='dev@tvc-hil.invalid',
    description='ROS-free core of tvc-hil: model, sensors, controllers, metrics, simulation.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'tvc = tvc_core.cli:main',
        ],
        # the industrial baseline, installed as a user's law would be
        'tvc.controllers': [
            'cascade = tvc_core.cascade:CascadeController',
        ],
    },
)

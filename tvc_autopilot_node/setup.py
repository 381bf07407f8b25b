from glob import glob

from setuptools import find_packages, setup

package_name = 'tvc_autopilot_node'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tvc-hil developers',
    maintainer_email='dev@tvc-hil.invalid',
    description='Pitch and yaw nozzle references for the TVC controller.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'autopilot_node = tvc_autopilot_node.autopilot_node:main',
        ],
    },
)

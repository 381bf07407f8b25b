from setuptools import find_packages, setup

package_name = 'tvc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['fastdds.xml', 'fastdds_subnet.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         ['tvc_ros/fastdds.xml', 'tvc_ros/fastdds_subnet.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tvc-hil developers',
    maintainer_email='dev@tvc-hil.invalid',
    description='ROS 2 adapters shared by the tvc-hil nodes.',
    license='Apache-2.0',
)

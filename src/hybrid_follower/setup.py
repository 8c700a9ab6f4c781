from setuptools import find_packages, setup

package_name = 'hybrid_follower'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Hybrid control team',
    maintainer_email='robotics@example.com',
    description=(
        'Hybrid force/motion synchronization controller (thesis eq. 4.29-4.32), the laws it is '
        'compared with, the safety layer and the follower node.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'follower_node = hybrid_follower.follower_node:main',
        ],
    },
)

from setuptools import find_packages, setup

package_name = 'wall_sensor'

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
    description='Wrist force/torque sensor node: the follower contact wrench as a real F/T sensor publishes it.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'wall_sensor_node = wall_sensor.sensor_node:main',
        ],
    },
)

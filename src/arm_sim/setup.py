from setuptools import find_packages, setup

package_name = 'arm_sim'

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
    description='Simulated 6-DOF arm of the thesis (DH model in pinocchio), wall contact physics and the plant node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = arm_sim.plant_node:main',
            'clock_node = arm_sim.clock_node:main',
            'export_urdf = arm_sim.urdf:main',
        ],
    },
)

from setuptools import find_packages, setup

package_name = 'hybrid_leader'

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
    description="The leader arm's own task-space tracking controller (unaware of followers).",
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'leader_node = hybrid_leader.leader_node:main',
        ],
    },
)

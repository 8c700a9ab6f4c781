from setuptools import find_packages, setup

package_name = 'hybrid_analysis'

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
        'Metrics, bag analysis, plots and report of runs, the stability tool of the sampled contact loop '
        'and the controller comparison engine.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'stability = hybrid_analysis.stability:main',
        ],
    },
)

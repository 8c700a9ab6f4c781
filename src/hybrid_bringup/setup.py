from pathlib import Path

from setuptools import find_packages, setup

package_name = 'hybrid_bringup'
# config/ (robot, controllers, scenarios) is installed as this package's share data. The repository keeps it at
# the top level (design card); src/hybrid_bringup/config is a symbolic link to it.
HERE = Path(__file__).resolve().parent
CONFIG_FILES: dict[str, list[str]] = {}
for path in sorted((HERE / 'config').rglob('*')):
    if path.is_file():
        folder = path.parent.relative_to(HERE)
        CONFIG_FILES.setdefault(f'share/{package_name}/{folder}', []).append(str(path.relative_to(HERE)))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        *CONFIG_FILES.items(),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Hybrid control team',
    maintainer_email='robotics@example.com',
    description=(
        'Scenario files and their loader, the headless loop, the graph runner and the recorder; '
        'installs config/ as share data.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = hybrid_bringup.recorder:main',
            'markers_node = hybrid_bringup.markers_node:main',
            'meshcat_server = hybrid_bringup.meshcat_server:main',
        ],
    },
)

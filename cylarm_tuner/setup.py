from glob import glob

from setuptools import find_packages, setup

package_name = 'cylarm_tuner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.xml')),
        # Executables where `ros2 run` looks (<prefix>/lib/<pkg>/), from a pip install as well
        # as from colcon: console_scripts would land in <venv>/bin under pip.
        ('lib/' + package_name, glob('scripts/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='cylarm maintainers',
    maintainer_email='maintainers@cylarm.invalid',
    description='Episode runner, metrics, WOA tuner and comparison report for the cylindrical arm.',
    license='Apache-2.0',
)

from glob import glob

from setuptools import find_packages, setup

package_name = 'cylarm_sim_node'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # Executables where `ros2 run` looks (<prefix>/lib/<pkg>/), from a pip install as well
        # as from colcon: console_scripts would land in <venv>/bin under pip.
        ('lib/' + package_name, glob('scripts/*')),
        # The arm's URDF for RViz / robot_state_publisher users (the node publishes the same
        # text, generated from its parameters, on /robot_description).
        ('share/' + package_name + '/urdf', glob('urdf/*.urdf')),
        # The same arm as an MJCF for MuJoCo (what `engine:=mujoco` simulates at the defaults).
        ('share/' + package_name + '/mjcf', glob('mjcf/*.xml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='cylarm maintainers',
    maintainer_email='maintainers@cylarm.invalid',
    description='Simulator of the 3-DOF cylindrical arm and its ROS 2 node.',
    license='Apache-2.0',
)

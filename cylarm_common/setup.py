from setuptools import find_packages, setup

package_name = 'cylarm_common'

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
    maintainer='cylarm maintainers',
    maintainer_email='maintainers@cylarm.invalid',
    description='What the cylarm simulator and controller share: the arm model, parameter '
                'machinery, node start-up and interface constants.',
    license='Apache-2.0',
)

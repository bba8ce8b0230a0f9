from setuptools import find_packages, setup

package_name = 'pam_pogo_common'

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
    maintainer='PAM/POGO workcell maintainers',
    maintainer_email='maintainers@pam-pogo.dev',
    description='ROS-side helpers shared by the PAM/POGO nodes.',
    license='Apache-2.0',
)

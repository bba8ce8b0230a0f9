from setuptools import find_packages, setup

package_name = 'pam_pogo_control'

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
    description='Kinematics, control, replay, recorder and CLI of the PAM/POGO workcell.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'kinematics = pam_pogo_control.kinematics_node:main',
            'controller = pam_pogo_control.controller_node:main',
            'replay = pam_pogo_control.replay_node:main',
            'recorder = pam_pogo_control.recorder_node:main',
            'container = pam_pogo_control.container:main',
            'pam-pogo = pam_pogo_control.cli:main',
        ],
    },
)

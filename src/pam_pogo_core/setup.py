"""ROS-free algorithms of the PAM/POGO workcell, installed as an ament_python package.

The repository's ``config/`` directory (geometry, subjects, node parameters, graphs) is
installed to ``share/pam_pogo_core/config`` so nodes find it under ``ros2 run``.
"""
import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'pam_pogo_core'
here = os.path.dirname(os.path.abspath(__file__))


def config_files():
    out = {}
    for path in glob('config/**/*', recursive=True):
        if os.path.isfile(path):
            sub = os.path.dirname(path)
            out.setdefault(os.path.join('share', package_name, sub), []).append(path)
    return sorted(out.items())


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + config_files(),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='PAM/POGO workcell maintainers',
    maintainer_email='maintainers@pam-pogo.dev',
    description='ROS-free algorithms of the PAM/POGO workcell.',
    license='Apache-2.0',
)

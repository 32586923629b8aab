"""Build script of the uam_tools ament_python package."""

from glob import glob
import re

from setuptools import find_packages, setup

package_name = 'uam_tools'
# One version, read from package.xml so the two never drift.
with open('package.xml', encoding='utf-8') as package_xml:
    package_xml_text = package_xml.read()
version = re.search(r'<version>(.+?)</version>', package_xml_text).group(1)
package_description = re.search(r'<description>(.+?)</description>', package_xml_text,
                                re.S).group(1)

setup(
    name=package_name,
    version=version,
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='uam-atm maintainers',
    maintainer_email='maintainers@uam-atm.dev',
    description=package_description,
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'uam = uam_tools.cli:main',
            'recorder = uam_tools.recorder:main',
            'replay = uam_tools.replay:main',
            'live_view = uam_tools.live_view:main',
            'smoke_talker = uam_tools.smoke:talker_main',
            'smoke_listener = uam_tools.smoke:listener_main',
        ],
    },
)

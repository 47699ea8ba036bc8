from setuptools import find_packages, setup

PACKAGE = "spsp_bridge"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="spsp developers",
    maintainer_email="spsp@example.org",
    description="Bridge from spsp force commands and mocap poses to real robots.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bridge_node = spsp_bridge.nodes.bridge_node:main",
            "fake_robot = spsp_bridge.nodes.fake_robot:main",
            "estop = spsp_bridge.nodes.estop:main",
        ]
    },
)

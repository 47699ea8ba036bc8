from setuptools import find_packages, setup

PACKAGE = "spsp_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", ["config/fastdds_lossy_links.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="spsp developers",
    maintainer_email="spsp@example.org",
    description="The ROS layer the spsp nodes share: topic names, QoS, conversion, lifecycle.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)

from setuptools import find_packages, setup

PACKAGE = "spsp_bringup"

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
    description="Bringing an spsp swarm up: the launcher and the demo.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["swarm = spsp_bringup.swarm:main", "demo = spsp_bringup.demo:main"]
    },
)

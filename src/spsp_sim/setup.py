from setuptools import find_packages, setup

PACKAGE = "spsp_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["*.c"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="spsp developers",
    maintainer_email="spsp@example.org",
    description="Batched and pymunk simulators of the spsp tasks, and the sim node.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["sim_node = spsp_sim.nodes.sim_node:main"]},
)

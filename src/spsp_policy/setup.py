from setuptools import find_packages, setup

PACKAGE = "spsp_policy"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["*.c"]},  # _fused.c, compiled on first use (spsp_policy.fused)
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="spsp developers",
    maintainer_email="spsp@example.org",
    description="SPSP and TRANSFER swarm policies, PPO training and the policy node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "policy_node = spsp_policy.nodes.policy_node:main",
            "policy_container = spsp_policy.nodes.policy_container:main",
        ]
    },
)

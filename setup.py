"""ament_python package definition for ikt_ros (also a plain pip-installable package)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ikt_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["data/*.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/msg_schemas/msg", glob("msg_schemas/msg/*.msg")),
        (f"share/{PACKAGE}/msg_schemas/srv", glob("msg_schemas/srv/*.srv")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "scikit-learn>=1.4,<1.11",
        "torch>=2.2",
        "librosa>=0.10",
        "soundfile>=0.12",  # its wheels bundle libsndfile >= 1.1, which decodes MP3
        "rosbags>=0.10",
        "mcap>=1.1",
        "pyyaml>=6",
        "tqdm>=4.60",
        "matplotlib>=3.7",
        "safetensors>=0.4",
        "joblib>=1.3",
    ],
    extras_require={
        "dev": [
            "pytest>=7",
            "ruff>=0.6",
            "mypy>=1.10",
            "hypothesis>=6.100",
            "types-PyYAML",
            "types-tqdm",
            "colcon-common-extensions",
            "colcon-ros",
        ],
        # Optional: run the evaluation sweep on a Dask cluster (ikt evaluate --backend dask).
        "dask": ["dask[distributed]>=2024.1"],
    },
    zip_safe=True,
    maintainer="ikt_ros maintainers",
    maintainer_email="maintainers@ikt-ros.invalid",
    description="Cross-robot transfer of non-visual object property knowledge (EDN, KEMA).",
    license="MIT",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "ikt = ikt_ros.cli:run",
            "feature_extractor = ikt_ros.nodes.feature_extractor:main",
            "transfer_node = ikt_ros.nodes.transfer_node:main",
            "bag_replay = ikt_ros.nodes.bag_replay:main",
        ],
    },
)

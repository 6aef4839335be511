"""Package discovery for setuptools (the rest of the metadata is in pyproject.toml).

The code packages are found as usual; the top-level folder ``configs/`` (the DBC, the EDS
files and the example configurations) is shipped as the package ``softplc_configs``, so an
installed wheel finds its data with ``importlib.resources`` (pyproject.toml alone cannot
combine ``packages.find`` with a renamed package directory).
"""

from setuptools import find_packages, setup

CODE = ["plc_runtime*", "function_blocks*", "identification*", "plant_sim*"]

setup(packages=[*find_packages(include=CODE), "softplc_configs"],
      package_dir={"softplc_configs": "configs"})

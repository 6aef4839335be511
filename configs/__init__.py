"""The data shipped with softplc: DBC, EDS files and example configurations.

Installed as the package ``softplc_configs`` (see pyproject.toml, ``package-dir``), so that
``importlib.resources.files("softplc_configs")`` finds them in a wheel as in a checkout.
"""

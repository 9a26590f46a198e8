"""The ``nova-data`` command line (installed as the ``nova_data_cli`` package)."""

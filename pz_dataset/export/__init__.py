"""Exporters of episodes to other tools' formats.

Each exporter is its own module and imports its optional dependency itself
(install ``pointzero-toolkit[export]``), so importing this package is free:

- :mod:`pz_dataset.export.usd`: one episode as a USD stage (``pz export usd``).
"""

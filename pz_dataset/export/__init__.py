"""Exporters of episodes to other tools' formats.

Each exporter is its own module and imports its optional dependency itself
(install ``pointzero-toolkit[export]``, or ``[rerun]`` for Rerun), so importing
this package is free:

- :mod:`pz_dataset.export.usd`: one episode as a USD stage (``pz export usd``).
- :mod:`pz_dataset.export.rrd`: one episode as a Rerun recording (``pz convert --to
  rerun``, ``pz show --rerun``; the ``rerun`` extra).
"""

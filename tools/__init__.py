"""Tooling around the library (not packaged; the library never imports it): each script
runs as ``python -m tools.<area>.<script>`` from the root of a checkout. ``perf`` measures,
``gpu`` is the GPU kit, ``leaderboard_run`` trains and scores every learned entry,
``docs`` writes the generated doc tables, ``checksums`` records the checksum tests' data.
"""

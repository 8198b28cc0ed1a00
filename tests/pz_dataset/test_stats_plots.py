"""`pz stats`: the plots' count axes carry integer ticks; the progress bar is on stderr
and only where stderr is a terminal."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pz_dataset import cli
from pz_dataset.inspect import stats_figures
from pz_dataset.io.reader import open_dataset


def _integral(ticks) -> bool:
    t = np.asarray(ticks, dtype=float)
    return bool(np.all(t == np.round(t)))


def test_count_axes_have_integer_ticks(dataset_dir):
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    figs = stats_figures(open_dataset(dataset_dir))
    try:
        assert list(figs) == ["motion", "points", "visibility"]
        for name in ("motion", "points"):
            ax = figs[name].axes[0]
            # six episodes: histogram bars of 1 or 2, where the default locator would
            # put ticks at 0.25, 0.5, ...
            assert max(p.get_height() for p in ax.patches) <= 6
            assert isinstance(ax.yaxis.get_major_locator(), MaxNLocator)
            assert _integral(ax.get_yticks()), (name, ax.get_yticks())
        assert _integral(figs["points"].axes[0].get_xticks())  # N is a count as well
        vis = figs["visibility"].axes[0]
        assert _integral(vis.get_xticks())  # frame indices
    finally:
        for f in figs.values():
            plt.close(f)
    with pytest.raises(ValueError, match="max_episodes"):
        stats_figures(open_dataset(dataset_dir), max_episodes=0)


def test_progress_bar_only_on_a_terminal(dataset_dir, tmp_path, capsys, monkeypatch):
    argv = ["stats", str(dataset_dir), "--out", str(tmp_path / "a"), "--json"]
    assert cli.main(argv) == 0  # under pytest stderr is no terminal: no bar
    out, err = capsys.readouterr()
    assert json.loads(out)["out"] == str(tmp_path / "a")
    assert "stats:" not in err and "ep/s" not in err and "\r" not in err
    # where stderr is a terminal the bar is drawn, on stderr, never on stdout
    monkeypatch.setattr(cli, "progress_allowed", lambda: True)
    assert cli.main(["stats", str(dataset_dir), "--out", str(tmp_path / "b")]) == 0
    out, err = capsys.readouterr()
    assert "stats: 100%" in err and "6/6" in err
    assert "stats" not in out.replace(str(tmp_path), "")
    # and --no-progress turns it off there too
    assert cli.main(["stats", str(dataset_dir), "--out", str(tmp_path / "c"),
                     "--no-progress"]) == 0
    assert "stats:" not in capsys.readouterr().err

"""Static figures: the lines drawn are the dashboard's numbers, read back from the Figure and
from the SVG file the CLI writes."""

from __future__ import annotations

import re

import numpy as np
import pytest

from imulab.cli import main
from imulab.errors import InputError
from imulab.io.export import write_csv
from imulab.service.allan import allan_summary
from imulab.sim import simulate
from imulab.viz.figures import allan_figure, attitude_figure, break_at_wraps, save_figure


def _nan(seq):
    return np.array([np.nan if v is None else v for v in seq], dtype=float)


@pytest.fixture(scope="module")
def static_log():
    return simulate(duration=1200.0, rate=50.0, profile="static", sensor="mpu6050", seed=3).log


def test_allan_figure_lines_are_the_api_numbers(static_log):
    summary = allan_summary(static_log)
    fig = allan_figure(summary)
    axes = fig.get_axes()
    assert len(axes) == len(summary["sensors"])
    for ax, (sensor, s) in zip(axes, summary["sensors"].items(), strict=True):
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        assert s["unit"] in ax.get_ylabel()
        lines = {line.get_gid(): line for line in ax.get_lines()}
        drawn_terms = 0
        for i, axis in enumerate("xyz"):
            line = lines[f"adev-{axis}"]
            np.testing.assert_array_equal(line.get_xdata(), _nan(s["tau"]))
            np.testing.assert_array_equal(line.get_ydata(), _nan(s["adev"][i]))
            for term in ("white", "bias_instability", "random_walk"):
                curve = (s["model"].get(term) or [None] * 3)[i]
                if curve is None:
                    assert f"{term}-{axis}" not in lines
                else:
                    np.testing.assert_array_equal(lines[f"{term}-{axis}"].get_ydata(), _nan(curve))
                    drawn_terms += 1
        assert drawn_terms >= 3, sensor  # at least the white noise line of every axis


def test_cli_writes_the_figure_with_its_lines(static_log, tmp_path, capsys):
    log_path = tmp_path / "static.csv"
    write_csv(log_path, static_log)
    out = tmp_path / "allan.svg"
    assert main(["allan", str(log_path), "--plot", str(out)]) == 0
    svg = out.read_text()
    ids = set(re.findall(r'<g id="([a-z_]+-[xyz])"', svg))
    assert {"adev-x", "adev-y", "adev-z", "white-x"} <= ids
    png = tmp_path / "allan.png"
    assert main(["allan", str(log_path), "--plot", str(png), "--json"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_attitude_cli_plot(tmp_path):
    sim = simulate(duration=30.0, rate=100.0, profile="slow-rotation", seed=1)
    path = tmp_path / "moving.csv"
    write_csv(path, sim.log)
    out = tmp_path / "att.pdf"
    assert main(["attitude", str(path), "--estimator", "imulab", "--plot", str(out)]) == 0
    assert out.read_bytes()[:5] == b"%PDF-"


def test_angles_break_at_wraps_instead_of_walls():
    t = np.arange(6.0)
    yaw = np.array([170.0, 178.0, -177.0, -170.0, 175.0, 179.0])
    tt, yy = break_at_wraps(t, yaw)
    assert np.isnan(yy).sum() == 2 and np.isnan(tt).sum() == 2
    assert np.nanmax(np.abs(np.diff(yy[~np.isnan(yy)][:2]))) < 180
    fig = attitude_figure(
        t, {"est": np.column_stack([yaw, yaw, yaw]), "reference": np.zeros((6, 3))}
    )
    line = next(ln for ln in fig.get_axes()[2].get_lines() if ln.get_gid() == "est-yaw")
    np.testing.assert_array_equal(line.get_ydata(), yy)


def test_unknown_figure_type_is_refused(static_log):
    with pytest.raises(InputError, match=r"\.png, \.svg or \.pdf"):
        save_figure(allan_figure(allan_summary(static_log)), "out.jpeg")

"""Plots: headless PNG/SVG output, unit labels and subplots per unit, the time window, a
layout without overlapping text, clear errors (no matplotlib, no display, bad signal), and
the `circsim plot` command through `circsim.cli.main`."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib", reason="matplotlib (the plot extra) is not installed")

from circsim import api  # noqa: E402
from circsim.cli import main  # noqa: E402
from circsim.errors import CircsimError, UsageError  # noqa: E402
from circsim.plot import draw, plot_signals  # noqa: E402
from circsim.results.waveforms import Result  # noqa: E402

RC = """RC charging through 1k into 1u
V1 in 0 PULSE(0 1 0 1u 1u 1 2)
R1 in out {RVAL}
C1 out 0 1u
.PARAM RVAL=1k
.TRAN 10u 5m
.END
"""

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def rc() -> Result:
    return api.simulate(RC)


def _cardio_result() -> Result:
    t = np.linspace(0.0, 1.6, 401)
    phase = 2 * np.pi * t / 0.8
    return Result(
        time=t,
        signals={
            "V(lv)": 60 + 55 * np.sin(phase),
            "V(ao)": 95 + 20 * np.sin(phase),
            "I(v_ao)": np.maximum(0.0, 400 * np.sin(phase)),
            "V(vol)": 90 + 35 * np.cos(phase),
            "V(emx)": 2.5 + 0 * t,
        },
        title="synthetic heart",
        units={"V(lv)": "V", "V(ao)": "V", "I(v_ao)": "A", "V(vol)": "V", "V(emx)": "V"},
        meta={
            "annotations": [
                ("units", "cardio"),
                ("role", "lv_volume V(vol)"),
                ("unit", "V(emx) mmHg/mL"),
            ]
        },
    )


def _figure():
    from matplotlib.figure import Figure

    return Figure(figsize=(9, 8), layout="constrained")


def test_png_is_written_headless(rc, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out = tmp_path / "rc.png"
    fig = plot_signals(rc, ["V(out)", "V(in)", "I(V1)"], out)
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 5000  # a drawn figure, not an empty canvas
    # voltages and the current are on separate subplots, labelled with SI units
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["voltage (V)", "current (A)"]
    assert fig.axes[-1].get_xlabel() == "time (s)"
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["V(out)", "V(in)"]


def test_svg_by_extension(rc, tmp_path):
    out = tmp_path / "rc.svg"
    plot_signals(rc, ["v(OUT)"], out)
    assert out.read_text().lstrip().startswith(("<?xml", "<svg"))


def test_plotted_data_is_the_result(rc):
    fig = _figure()
    (ax,) = draw(fig, rc, ["V(out)"])
    x, y = ax.get_lines()[0].get_data()
    np.testing.assert_array_equal(x, rc.time)
    np.testing.assert_array_equal(y, rc["V(out)"])
    # default window: the whole run
    assert ax.get_xlim() == (rc.time[0], rc.time[-1])


def test_difference_signal_is_plotted(rc):
    (ax,) = draw(_figure(), rc, ["V(in,out)"])
    _, y = ax.get_lines()[0].get_data()
    np.testing.assert_allclose(y, rc["V(in)"] - rc["V(out)"])


def test_cardio_units_and_one_subplot_per_unit():
    r = _cardio_result()
    fig = _figure()
    axes = draw(fig, r, ["V(lv)", "V(ao)", "I(v_ao)", "V(vol)", "V(emx)"])
    assert [ax.get_ylabel() for ax in axes] == [
        "pressure (mmHg)",
        "flow (mL/s)",
        "volume (mL)",
        "elastance (mmHg/mL)",
    ]
    assert [len(ax.get_lines()) for ax in axes] == [2, 1, 1, 1]


def test_caller_forces_units():
    r = _cardio_result()
    r.meta.clear()
    assert draw(_figure(), r, ["V(ao)"], units="cardio")[0].get_ylabel() == "pressure (mmHg)"
    assert draw(_figure(), r, ["V(ao)"])[0].get_ylabel() == "voltage (V)"


def test_roles_imply_cardio_units():
    r = _cardio_result()
    r.meta["annotations"] = [("role", "aortic_pressure V(ao)"), ("role", "lv_volume V(vol)")]
    axes = draw(_figure(), r, ["V(ao)", "V(vol)"])
    assert [ax.get_ylabel() for ax in axes] == ["pressure (mmHg)", "volume (mL)"]
    # the role names the trace in the legend
    assert axes[0].get_legend().get_texts()[0].get_text() == "V(ao)  aortic pressure"


def test_ylabel_override_per_subplot():
    r = _cardio_result()
    axes = draw(_figure(), r, ["V(ao)", "I(v_ao)"], ylabel=["aortic pressure (mmHg)"])
    assert [ax.get_ylabel() for ax in axes] == ["aortic pressure (mmHg)", "flow (mL/s)"]


def test_time_window():
    r = _cardio_result()
    (ax,) = draw(_figure(), r, ["V(ao)"], tmin=0.5, tmax=1.0)
    assert ax.get_xlim() == (0.5, 1.0)
    x, _ = ax.get_lines()[0].get_data()
    # only the window (plus one point either side), not the whole run
    assert x[0] < 0.5 <= x[1] and x[-2] <= 1.0 < x[-1]
    assert len(x) < len(r.time) / 2


@pytest.mark.parametrize(
    "tmin, tmax, message",
    [(1.0, 0.5, "empty time window"), (5.0, None, "outside the result")],
)
def test_bad_time_window(tmin, tmax, message):
    with pytest.raises(UsageError, match=message):
        draw(_figure(), _cardio_result(), ["V(ao)"], tmin=tmin, tmax=tmax)


def test_no_text_overlaps():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    r = _cardio_result()
    r.title = "A long title " * 12
    fig = _figure()
    FigureCanvasAgg(fig)
    axes = draw(fig, r, ["V(lv)", "V(ao)", "I(v_ao)", "V(vol)"])
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = []
    for ax in axes:
        boxes.append(("axes", ax.get_window_extent(renderer)))
        boxes.append(("legend", ax.get_legend().get_window_extent(renderer)))
        boxes.append(("ylabel", ax.yaxis.label.get_window_extent(renderer)))
    boxes.append(("xlabel", axes[-1].xaxis.label.get_window_extent(renderer)))
    boxes.append(("title", fig._suptitle.get_window_extent(renderer)))
    for i, (ka, a) in enumerate(boxes):
        for kb, b in boxes[i + 1 :]:
            assert not a.overlaps(b), f"{ka} overlaps {kb}"
    fig_box = fig.bbox
    for kind, box in boxes:
        assert box.x0 >= fig_box.x0 - 1 and box.x1 <= fig_box.x1 + 1, f"{kind} is cut off"


def test_stepped_result_one_line_per_run():
    r = api.simulate(RC.replace(".PARAM RVAL=1k", ".PARAM RVAL=1k\n.STEP PARAM RVAL LIST 1k 2k"))
    (ax,) = draw(_figure(), r, ["V(out)"])
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(legend) == 2 and "rval=1000" in legend[0].lower()
    ys = [line.get_data()[1] for line in ax.get_lines()]
    assert ys[0][-1] > ys[1][-1]  # the smaller R charges faster


def test_unknown_signal_is_a_usage_error(rc, tmp_path):
    with pytest.raises(UsageError, match="no signal 'V\\(nope\\)'.*V\\(out\\)"):
        plot_signals(rc, ["V(nope)"], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_unknown_image_format(rc, tmp_path):
    with pytest.raises(UsageError, match="image format"):
        plot_signals(rc, ["V(out)"], tmp_path / "x.bmpx")


def test_no_display_says_use_o(rc, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delitem(sys.modules, "ipykernel", raising=False)
    with pytest.raises(UsageError, match="-o fig.png"):
        plot_signals(rc, ["V(out)"])


def test_missing_matplotlib_says_how_to_install(rc, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(CircsimError, match=r"pip install 'circsim\[plot\]'"):
        plot_signals(rc, ["V(out)"], tmp_path / "x.png")


# --- the command line --------------------------------------------------------------------


@pytest.fixture(scope="module")
def rc_csv(tmp_path_factory, rc):
    path = tmp_path_factory.mktemp("plotcli") / "rc.csv"
    rc.to_csv(path)
    return path


def test_cli_plot_writes_png(rc_csv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc_ = main(["plot", str(rc_csv), "V(out)", "I(v1)", "-o", "fig.png", "--tmin", "1e-3"])
    assert rc_ == 0
    assert (tmp_path / "fig.png").read_bytes()[:8] == PNG_MAGIC
    # a relative -o is said in full, so the user knows where it went
    assert f"wrote {(tmp_path / 'fig.png').resolve()}" in capsys.readouterr().err


def test_cli_plot_units_from_netlist(tmp_path):
    net = tmp_path / "h.cir"
    net.write_text("heart\n* circsim: units cardio\nR1 a 0 1\n.END\n")
    csv = tmp_path / "h.csv"
    _cardio_result().to_csv(csv)
    out = tmp_path / "h.svg"
    assert main(["plot", str(csv), "V(ao)", "--netlist", str(net), "-o", str(out)]) == 0
    assert "pressure (mmHg)" in out.read_text()


def test_cli_plot_raw_file(rc, tmp_path):
    raw = tmp_path / "rc.raw"
    rc.to_raw(raw, binary=True)
    out = tmp_path / "fig.png"
    assert main(["plot", str(raw), "v(out)", "-o", str(out), "--units", "si"]) == 0
    assert out.stat().st_size > 5000


@pytest.mark.parametrize(
    "extra, message",
    [
        (["V(nope)", "-o", "{tmp}/x.png"], "no signal"),
        (["V(out)", "-o", "{tmp}/x.png", "--tmin", "9"], "outside the result"),
        (["V(out)", "-o", "{tmp}/x.nope"], "image format"),
    ],
)
def test_cli_plot_errors_are_messages(rc_csv, tmp_path, capsys, extra, message):
    argv = ["plot", str(rc_csv), *[a.format(tmp=tmp_path) for a in extra]]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_cli_plot_time_with_suffix(rc_csv, tmp_path, capsys):
    out = tmp_path / "w.png"
    assert main(["plot", str(rc_csv), "V(out)", "-o", str(out), "--tmin", "1m"]) == 0
    with pytest.raises(SystemExit) as info:
        main(["plot", str(rc_csv), "V(out)", "-o", str(out), "--tmax", "soon"])
    assert info.value.code == 2 and "not a time" in capsys.readouterr().err


def test_cli_plot_missing_file(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "none.csv"), "V(a)", "-o", str(tmp_path / "a.png")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_run_plot_after_a_run(tmp_path, monkeypatch):
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run.png"
    argv = ["run", str(net), "-q", "--plot", "V(out)", "I(V1)", "--plot-out", str(out)]
    assert main(argv) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert (tmp_path / "rc.csv").exists()


def test_window_path_with_a_display(rc, monkeypatch):
    import warnings

    monkeypatch.setenv("MPLBACKEND", "Agg")  # a "display" whose show() returns at once
    monkeypatch.setattr("circsim.plot.has_display", lambda: True)
    import matplotlib.pyplot as plt

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Agg says it cannot show a window
        fig = plot_signals(rc, ["V(out)"])
    try:
        assert fig.axes[0].get_ylabel() == "voltage (V)"
        assert len(fig.axes[0].get_lines()) == 1
    finally:
        plt.close(fig)

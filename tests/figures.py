"""Reading figures back: what the plotting functions drew, from the matplotlib artists themselves."""
import numpy as np

from eyehand_casadi.analysis import plots
from eyehand_casadi.model import layout


def capture_figures(monkeypatch, figures=None) -> dict:
    """Record every Figure the plotting functions save into `figures` (a new dict by default),
    keyed by the file's stem; the files are still written."""
    figures = {} if figures is None else figures
    save = plots.save_figure

    def recording(fig, path, formats=None, **kw):
        figures[plots.output_paths(path, formats)[0].stem] = fig
        return save(fig, path, formats, **kw)

    monkeypatch.setattr(plots, "save_figure", recording)
    return figures


def line(ax, label):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, (label, [ln.get_label() for ln in ax.get_lines()])
    return found[0]


def assert_plane_shows(fig, mean, fixations, atol=1e-12):
    """Figure 1(b): each hand's and the gaze's path is the solution's, the obstacles sit at their
    means, and one marker per fixation at the fixation's place, in order."""
    ax = fig.axes[0]
    for label, i in (("left hand (hand1)", layout.HAND1), ("right hand (hand2)", layout.HAND2),
                     ("gaze", layout.GAZE)):
        np.testing.assert_allclose(line(ax, label).get_xydata(), mean[:, i:i + 2], rtol=0, atol=atol)
    centres = [np.asarray(p.get_xy()) + 0.5 * np.array([p.get_width(), p.get_height()]) for p in ax.patches]
    np.testing.assert_allclose(centres, [mean[0, i:i + 2] for i in layout.OBSTACLES], rtol=0, atol=atol)
    markers = [c for c in ax.collections if c.get_label() == "fixations"]
    if not fixations:
        assert markers == []
        return
    assert len(markers) == 1
    np.testing.assert_allclose(markers[0].get_offsets(), [[f["x"], f["y"]] for f in fixations], rtol=0, atol=atol)


def assert_time_shows(fig, t, mean, fixations, atol=1e-12):
    """Figure 1(c): x (top) and y (bottom) of hands and gaze against time, one bar per fixation
    over its duration at its place."""
    for c, ax in enumerate(fig.axes[:2]):
        for label, i in (("left hand", layout.HAND1), ("right hand", layout.HAND2), ("gaze", layout.GAZE)):
            np.testing.assert_allclose(line(ax, label).get_xydata(), np.column_stack([t, mean[:, i + c]]),
                                       rtol=0, atol=atol)
        bars = [col for col in ax.collections if col.get_label() == "fixations"]
        want = [[[f["start_s"], f["xy"[c]]], [f["end_s"], f["xy"[c]]]] for f in fixations]
        if not fixations:
            assert bars == []
            continue
        np.testing.assert_allclose(np.array(bars[0].get_segments()), want, rtol=0, atol=atol)


def assert_uncertainty_shows(fig, t, variance, floor=1e-12):
    """One line per uncertain element: its x variance against time (the log axis floors at 1e-12)."""
    ax = fig.axes[0]
    for e, name in enumerate(layout.UNCERTAIN_ELEMENTS):
        np.testing.assert_allclose(line(ax, name).get_xydata(),
                                   np.column_stack([t, np.maximum(variance[:, 2 * e], floor)]), rtol=1e-15, atol=0)

"""Evaluation figures (leader.eval.plots): written, non-empty PNGs with a title that says what
they show; the reliability-percentile curve averages the right points."""

from __future__ import annotations

import numpy as np
import pytest

from leader.eval import plots
from leader.eval.scene import errors_by_range

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def titles(monkeypatch):
    """Titles of the figures saved while the test runs."""
    seen: list[str] = []
    save = plots._save

    def recording(plt, fig, path):
        seen.append(fig.axes[0].get_title())
        save(plt, fig, path)

    monkeypatch.setattr(plots, "_save", recording)
    return seen


def _is_png(path) -> bool:
    data = path.read_bytes()
    return data.startswith(PNG_MAGIC) and len(data) > 2000


def test_figures_are_written_with_titles(tmp_path, titles):
    rng = np.random.default_rng(0)
    errs = [np.sort(rng.exponential(1.0, 500)) for _ in range(5)]
    plots.plot_error_cdf({"a": rng.exponential(1, 30), "b": [0.1, np.inf]},
                         tmp_path / "cdf.png", "CDF of position error")
    plots.plot_error_by_reliability(errs, tmp_path / "rel.png", "Error by reliability")
    plots.plot_error_histogram(np.concatenate(errs), tmp_path / "hist.png", "Histogram")
    ranges = [rng.uniform(0, 100, 500) for _ in errs]
    plots.plot_error_by_range(errors_by_range(errs, ranges), tmp_path / "range.png", "By range")
    for name in ("cdf.png", "rel.png", "hist.png", "range.png"):
        assert _is_png(tmp_path / name), name
    assert titles == ["CDF of position error", "Error by reliability", "Histogram", "By range"]
    assert not list(tmp_path.glob("*.tmp*"))  # written atomically


def test_empty_inputs_still_give_a_figure(tmp_path):
    plots.plot_error_histogram([], tmp_path / "h.png", "no points")
    plots.plot_error_by_reliability([], tmp_path / "r.png", "no frames")
    plots.plot_error_by_range(errors_by_range([], []), tmp_path / "b.png", "no voxels")
    assert all(_is_png(tmp_path / f"{name}.png") for name in "hrb")


def test_error_by_percentile_bins_sorted_errors():
    # Frame errors sorted by descending reliability: 0..99 -> bin k holds 5k .. 5k+4.
    centres, mean = plots.error_by_percentile([np.arange(100.0), np.arange(100.0) + 1], 20)
    np.testing.assert_allclose(centres, np.arange(2.5, 100, 5))
    np.testing.assert_allclose(mean, np.arange(20) * 5 + 2.5)

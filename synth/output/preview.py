"""Preview images of a generated dataset (matplotlib Agg, written atomically).

* ``preview/city.png``: top view of the city (semantic class of the highest surface, from
  vertical rays cast into the scene) with every sequence's trajectory coloured by split;
* ``preview/scan_<sequence>.png``: the first frame of the first sequence: a top view of its
  points coloured by intensity, and its range and intensity images (lasers by elevation x
  columns).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from leader.io import atomic_path
from synth.sensor.raycast import make_backend
from synth.world.scene import Scene, Semantic

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.figure import Figure

    from synth.output.sequences import SequencePlan
    from synth.output.writers import FrameScans
    from synth.sensor.model import SensorModel
    from synth.world.city import City

#: RGB of every semantic class in the top view.
SEMANTIC_RGB: dict[Semantic, tuple[float, float, float]] = {
    Semantic.UNLABELED: (1.0, 1.0, 1.0),
    Semantic.GROUND: (0.80, 0.74, 0.58),
    Semantic.ROAD: (0.33, 0.33, 0.35),
    Semantic.SIDEWALK: (0.68, 0.68, 0.68),
    Semantic.BUILDING: (0.72, 0.35, 0.25),
    Semantic.VEGETATION: (0.20, 0.60, 0.20),
    Semantic.TRUNK: (0.45, 0.30, 0.15),
    Semantic.POLE: (0.10, 0.10, 0.10),
    Semantic.SIGN: (0.95, 0.85, 0.10),
    Semantic.CAR: (0.20, 0.40, 0.85),
    Semantic.WALL: (0.55, 0.45, 0.40),
    Semantic.FENCE: (0.60, 0.50, 0.70),
    Semantic.CONSTRUCTION: (1.00, 0.55, 0.00),
}
SPLIT_COLOURS = {"train": "tab:blue", "test": "tab:red"}


def semantic_top_view(scene: Scene, bounds_2x3: NDArray[np.float64], cell_m: float,
                      backend: str = "open3d") -> NDArray[np.float64]:
    """(H, W, 3) RGB image, row 0 at the largest y: the class hit by a vertical ray per cell."""
    (x0, y0, _), (x1, y1, z1) = bounds_2x3
    xs = np.arange(x0 + cell_m / 2, x1, cell_m)
    ys = np.arange(y1 - cell_m / 2, y0, -cell_m)
    gx, gy = np.meshgrid(xs, ys)
    origins = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z1 + 10.0)])
    dirs = np.tile([0.0, 0.0, -1.0], (gx.size, 1))
    hits = make_backend(backend, scene).cast(origins, dirs, unit=True)
    sem = np.where(hits.hit_n, scene.semantic_f[np.maximum(hits.tri_id_n, 0)], 0)
    palette = np.array([SEMANTIC_RGB[s] for s in Semantic])  # classes are 0..12
    return palette[sem].reshape(*gx.shape, 3)


def save_figure(fig: Figure, path: Path) -> None:
    """PNG without a software tag (same input, same bytes), atomically."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)


def city_figure(city: City, sequences: Sequence[SequencePlan], title: str) -> Figure:
    import matplotlib.pyplot as plt

    bounds = city.bounds
    extent = float(max(bounds[1, :2] - bounds[0, :2]))
    image = semantic_top_view(city.scene(), bounds, max(extent / 1000.0, 0.25))
    fig, ax = plt.subplots(figsize=(9, 9))
    ax.imshow(image, extent=(bounds[0, 0], bounds[1, 0], bounds[0, 1], bounds[1, 1]))
    for seq in sequences:
        xy = seq.trajectory.positions_n3[:, :2]
        ax.plot(xy[:, 0], xy[:, 1], lw=2.5 if seq.split == "train" else 1.0, alpha=0.8,
                color=SPLIT_COLOURS[seq.split],
                label=f"{seq.split} {seq.name}")
    ax.legend(loc="upper right", fontsize=7)
    ax.set(xlabel="x (m)", ylabel="y (m)", title=title)
    return fig


def scan_figure(frame: FrameScans, model: SensorModel) -> Figure:
    """The first sensor's scan of ``frame``: top view, range and intensity images."""
    import matplotlib.pyplot as plt

    seq = frame.sequence
    name, scan = next(iter(frame.scans.items()))
    rows = np.argsort(np.argsort(-model.elevation_l))  # image row of every laser id
    range_img = np.full((model.table.n_lasers, model.columns), np.nan)
    inten_img = np.full_like(range_img, np.nan)
    range_img[rows[scan.laser_id_n], scan.column_n] = scan.range_n
    inten_img[rows[scan.laser_id_n], scan.column_n] = scan.intensity_n
    fig = plt.figure(figsize=(12, 9))
    top = fig.add_subplot(2, 1, 1)
    p = scan.points_n3
    top.scatter(p[:, 0], p[:, 1], c=scan.intensity_n, s=0.2, cmap="viridis", vmin=0, vmax=255)
    top.set(aspect="equal", xlim=(-60, 60), ylim=(-40, 40), title=f"{seq.name} {name} "
            f"t={frame.time_us}: {scan.n_points} points, colour = intensity")
    for k, (img, label) in enumerate(((range_img, "range (m)"), (inten_img, "intensity"))):
        ax = fig.add_subplot(4, 1, 3 + k)
        im = ax.imshow(img, aspect="auto", cmap="turbo" if k == 0 else "viridis",
                       interpolation="nearest")
        ax.set(ylabel="laser (top first)", xlabel="column" if k else None)
        fig.colorbar(im, ax=ax, label=label, pad=0.01)
    return fig


def write_previews(root: Path, city: City, sequences: Sequence[SequencePlan], title: str,
                   model: SensorModel, frame: FrameScans | None) -> list[Path]:
    """Write the preview PNGs into ``root/preview`` and return their paths.

    ``frame``: the sample scan (the generator passes the first frame of the first sequence
    with frames; None: no scan preview). Takes what it draws, not the generator's state, so
    that imports run one way (generate -> preview).
    """
    import matplotlib

    matplotlib.use("Agg")
    out = Path(root) / "preview"
    paths = [out / "city.png"]
    save_figure(city_figure(city, sequences, title), paths[0])
    if frame is not None:
        paths.append(out / f"scan_{frame.sequence.name}.png")
        save_figure(scan_figure(frame, model), paths[-1])
    return paths

"""PNG figures of a run directory (``result.csv`` + ``meta.json``), like the paper's Figs. 2 and 3.

Signals are found by variable name whatever the instance is called (``camera.u`` or
``cam.u``); a figure whose signals are absent is skipped. Figures:

* ``image_error.png`` — Δu, Δv and |Δy| against time (Figs. 2a/2d, 3a/3d);
* ``image_trajectory.png`` — real and desired image trajectories (Figs. 2b/2e, 3b/3e);
* ``commands.png`` — v, ω (AVSKC) or force, torque (AVSDC) (Figs. 2c/2f);
* ``image_velocity_error.png`` — estimated ẏ − ẏ_d (AVSDC, Figs. 3c/3f);
* ``estimates.png`` — how the parameter estimates φ̂_a, φ̂_b (and φ̂_d) move from their
  initial values;
* ``floor_path.png`` — the robot's path on the floor (axle midpoint and feature point).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .atomic import replacing
from .errors import WmrFmuError
from .master.recorder import read_result_csv
from .outdir import output_error


class RunData:
    """Columns of a ``result.csv`` addressed by variable name."""

    def __init__(self, run_dir: Path) -> None:
        csv_path = run_dir / "result.csv"
        if not csv_path.is_file():
            raise WmrFmuError(f"{run_dir}: no result.csv (run a scenario with --out {run_dir})")
        try:
            self.names, self.data = read_result_csv(csv_path)
        except (ValueError, OSError) as exc:
            raise WmrFmuError(f"{csv_path}: unreadable result ({exc})") from None
        if not self.names or self.names[0] != "time":
            raise WmrFmuError(f"{csv_path}: first column must be 'time'")
        self.meta: dict = {}
        meta_path = run_dir / "meta.json"
        if meta_path.is_file():
            try:
                self.meta = json.loads(meta_path.read_text(encoding="utf-8"))
            except (ValueError, OSError):
                self.meta = {}
        if isinstance(self.meta, dict) and "result_csv" in self.meta:
            check_pair(csv_path, meta_path, self.meta)
        self.time = self.data[:, 0]
        self._by_var: dict[str, int] = {}
        for i, n in enumerate(self.names[1:], start=1):
            var = n.split(".", 1)[-1]
            self._by_var.setdefault(var, i)
        self.prefer_image_point()

    def get(self, var: str) -> np.ndarray | None:
        i = self._by_var.get(var)
        return None if i is None else self.data[:, i]

    def prefer_image_point(self) -> None:
        """Make ``u``, ``v`` the image point: the instance that also reports ``visible`` or
        ``depth`` (the camera), not e.g. the plant's linear velocity ``v``."""
        prefixes = {n.rsplit(".", 1)[0] for n in self.names[1:] if "." in n}
        for marker in ("visible", "depth"):
            for pre in sorted(prefixes):
                cols = [f"{pre}.{x}" for x in ("u", "v", marker)]
                if all(c in self.names for c in cols):
                    self._by_var["u"] = self.names.index(f"{pre}.u")
                    self._by_var["v"] = self.names.index(f"{pre}.v")
                    return

    def has(self, *names: str) -> bool:
        return all(n in self._by_var for n in names)

    def label(self, var: str) -> str:
        i = self._by_var.get(var)
        return self.names[i] if i is not None else var

    @property
    def title(self) -> str:
        sc = self.meta.get("scenario", {})
        name = sc.get("name", "")
        status = self.meta.get("status")
        return f"{name}" + (f" ({status})" if status and status != "ok" else "")


def file_identity(path: Path) -> dict[str, object]:
    """``{"sha256": …, "bytes": …}`` of a file, as ``meta.json`` records its ``result.csv``."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
            size += len(block)
    return {"sha256": h.hexdigest(), "bytes": size}


def check_pair(csv_path: Path, meta_path: Path, meta: dict) -> None:
    """Refuse a ``result.csv`` that is not the one the ``meta.json`` beside it describes (a run
    that failed into a folder holding an older result, or a file copied or edited since)."""
    expected = meta.get("result_csv")
    status = meta.get("status", "?")
    if expected is None:
        raise WmrFmuError(
            f"{csv_path}: not from the run in {meta_path} (status {status}; that run wrote no "
            "result.csv): an older run's result; run the scenario again")
    try:
        actual = file_identity(csv_path)
    except OSError as exc:
        raise WmrFmuError(f"{csv_path}: unreadable ({exc.strerror})") from None
    if not isinstance(expected, dict) or actual != {k: expected.get(k) for k in actual}:
        raise WmrFmuError(
            f"{csv_path}: does not belong to {meta_path} (status {status}): its SHA-256 or size "
            "differs from the one that run wrote — another run's result, or edited since")


def _save(fig: object, path: Path) -> Path:
    import matplotlib.pyplot as plt

    try:
        with replacing(path, suffix=path.suffix, mkdir=False) as tmp:
            fig.savefig(tmp, dpi=110)  # type: ignore[attr-defined]
    except OSError as exc:
        raise output_error(path, exc) from None
    finally:
        plt.close(fig)  # type: ignore[arg-type]
    return path


def _image_error(d: RunData) -> tuple[np.ndarray, np.ndarray] | None:
    if d.has("image_error_u", "image_error_v"):
        return d.get("image_error_u"), d.get("image_error_v")  # type: ignore[return-value]
    if d.has("u", "v", "u_d", "v_d"):
        return d.get("u") - d.get("u_d"), d.get("v") - d.get("v_d")  # type: ignore[operator]
    return None


def _path_figure(plt: object, d: RunData, main: tuple[str, str, str],
                 other: tuple[str, str, str], axis_labels: tuple[str, str], title: str,
                 path: Path) -> Path:
    """A square x–y plot of ``main`` (with its start point) and, if recorded, ``other``."""
    fig, ax = plt.subplots(figsize=(6, 6))  # type: ignore[attr-defined]
    x, y = d.get(main[0]), d.get(main[1])
    ax.plot(x, y, label=main[2])
    if d.has(other[0], other[1]):
        ax.plot(d.get(other[0]), d.get(other[1]), "--", label=other[2])
    ax.plot(x[0], y[0], "o", color="C0", label="start")  # type: ignore[index]
    ax.set_xlabel(axis_labels[0])
    ax.set_ylabel(axis_labels[1])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def make_plots(run_dir: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Write the PNGs of a run directory (into ``out_dir``, default the run directory).

    Returns the files written (empty when none of the plotted signals was recorded).
    """
    run = Path(run_dir)
    d = RunData(run)  # refused (a missing or mismatched result.csv) before matplotlib is loaded
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dest = Path(out_dir) if out_dir is not None else run
    try:
        dest.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(dest, exc, "cannot create the folder for the plots") from None
    t = d.time
    written: list[Path] = []
    title = d.title

    err = _image_error(d)
    if err is not None:
        du, dv = err
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(t, du, label="Δu")
        ax.plot(t, dv, label="Δv")
        ax.plot(t, np.hypot(du, dv), "k--", lw=0.8, label="|Δy|")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("image error [px]")
        ax.set_title(f"{title}: position errors on the image plane")
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        written.append(_save(fig, dest / "image_error.png"))

    if d.has("u", "v"):
        written.append(_path_figure(
            plt, d, ("u", "v", "real"), ("u_d", "v_d", "desired"), ("u [px]", "v [px]"),
            f"{title}: real and desired image trajectory", dest / "image_trajectory.png"))

    pairs = [("v_cmd", "omega_cmd", "v [m/s]", "ω [rad/s]"),
             ("force_cmd", "torque_cmd", "force [N]", "torque [N·m]")]
    for a, b, la, lb in pairs:
        if d.has(a, b):
            fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
            axes[0].plot(t, d.get(a))
            axes[0].set_ylabel(la)
            axes[1].plot(t, d.get(b), color="C1")
            axes[1].set_ylabel(lb)
            axes[1].set_xlabel("time [s]")
            axes[0].set_title(f"{title}: control input")
            for ax in axes:
                ax.grid(True, alpha=0.3)
            if a == "force_cmd":
                for ax in axes:
                    ax.set_yscale("symlog", linthresh=10.0)
            fig.tight_layout()
            written.append(_save(fig, dest / "commands.png"))
            break

    if d.has("image_velocity_u", "image_velocity_v", "u_d_dot", "v_d_dot"):
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(t, d.get("image_velocity_u") - d.get("u_d_dot"), label="Δu̇")  # type: ignore[operator]
        ax.plot(t, d.get("image_velocity_v") - d.get("v_d_dot"), label="Δv̇")  # type: ignore[operator]
        ax.set_xlabel("time [s]")
        ax.set_ylabel("image velocity error [px/s]")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_title(f"{title}: velocity errors on the image plane (estimated ẏ)")
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        written.append(_save(fig, dest / "image_velocity_error.png"))

    groups = [(g, [f"phi_{g}_{i}" for i in range(1, n + 1)]) for g, n in (("a", 8), ("b", 5),
                                                                          ("d", 5))]
    groups = [(g, [n for n in names if d.has(n)]) for g, names in groups]
    groups = [(g, names) for g, names in groups if names]
    if groups:
        fig, axes = plt.subplots(len(groups), 1, figsize=(7, 2.6 * len(groups)), sharex=True,
                                 squeeze=False)
        for ax, (g, names) in zip(axes[:, 0], groups, strict=True):
            for n in names:
                x = d.get(n)
                ax.plot(t, x - x[0], label=f"φ̂_{g},{n.rsplit('_', 1)[1]}")  # type: ignore[index,operator]
            ax.set_ylabel(f"φ̂_{g} − φ̂_{g}(0)")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, ncol=4, loc="best")
        axes[-1, 0].set_xlabel("time [s]")
        axes[0, 0].set_title(f"{title}: parameter estimates (change from the initial value)")
        fig.tight_layout()
        written.append(_save(fig, dest / "estimates.png"))

    if d.has("x_b", "y_b"):
        written.append(_path_figure(
            plt, d, ("x_b", "y_b", "axle midpoint (x_b, y_b)"), ("x_p", "y_p", "feature point"),
            ("x [m]", "y [m]"), f"{title}: path of the robot on the floor",
            dest / "floor_path.png"))

    return written

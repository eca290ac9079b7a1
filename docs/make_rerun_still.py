"""The Rerun still of the README (docs/rerun_still_paper_physics_4.png): a recording's content
at one tick, drawn as the viewer lays it out (the 3D world, one agent's velocity plane, the
metrics up to that tick), read back from the .rrd file with the SDK's reader, for documentation
where no viewer can run. Needs the ``viz`` extra (rerun-sdk) and the ``plots`` extra (matplotlib)::

    python -m bullet_swarm.run paper_physics_4 --duration 10 --no-video --rerun /tmp/pp4.rrd
    python docs/make_rerun_still.py /tmp/pp4.rrd --tick 150 --out docs/rerun_still_paper_physics_4.png
"""

from __future__ import annotations

import argparse

import numpy as np

from bullet_swarm import extras
from bullet_swarm.output.rerun_log import TICK


def read_recording(path) -> dict[str, list[tuple[int | None, dict]]]:
    """A recording read back with the SDK's reader (``rerun.chunk.RrdReader``): per entity
    path, its rows as (tick or None for static, {component: value}), in tick order."""
    import rerun.chunk as rr_chunk

    out: dict[str, list] = {}
    for chunk in rr_chunk.RrdReader(path).store().stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        ticks = batch.column(TICK).to_pylist() if TICK in batch.schema.names else \
            [None] * batch.num_rows
        cols = {n: batch.column(n).to_pylist() for n in names}
        rows = out.setdefault(chunk.entity_path, [])
        for r, tick in enumerate(ticks):
            rows.append((tick, {n: cols[n][r] for n in names}))
    for rows in out.values():
        rows.sort(key=lambda row: -1 if row[0] is None else row[0])
    return out


def _latest(rec: dict, path: str, component: str, tick: int):
    """The value of ``component`` at ``path`` at ``tick`` (the latest at or before it)."""
    value = None
    for t, row in rec.get(path, []):
        if t is not None and t > tick:
            break
        if row.get(component) is not None:
            value = row[component]
    return value


def _colour(packed) -> tuple:
    """A packed 0xRRGGBBAA colour as matplotlib RGB."""
    v = int(packed)
    return ((v >> 24) & 255) / 255.0, ((v >> 16) & 255) / 255.0, ((v >> 8) & 255) / 255.0


def stills(path, tick: int, out_png, agent: int = 0, metrics=("min_horizontal_distance_m",
                                                               "overlap_threshold_m")) -> None:
    """Draw a recording's content at ``tick`` as the viewer lays it out (for documentation,
    where no viewer can run): the 3D world (curve, drones, trails, plans, references,
    particles), agent ``agent``'s velocity plane (half-planes, velocity arrows) and the
    ``metrics`` up to that tick; read back from the file with the SDK's reader."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = read_recording(path)
    fig = plt.figure(figsize=(12.0, 4.4), dpi=100)
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    curve = _latest(rec, "/world/curve", "LineStrips3D:strips", tick)
    if curve:
        c = np.asarray(curve[0])
        ax.plot(c[:, 0], c[:, 1], c[:, 2], color="0.2", lw=1.0)
    parts = _latest(rec, "/world/particles", "Points3D:positions", tick)
    if parts:
        q = np.asarray(parts)
        ax.scatter(q[:, 0], q[:, 1], q[:, 2], s=0.3, color=(0.1, 0.37, 0.78), alpha=0.5)
    names = sorted({p.split("/")[3] for p in rec if p.startswith("/world/drones/")
                    and p.count("/") == 3})
    trails = _latest(rec, "/world/trails", "LineStrips3D:strips", tick) or []
    tcols = _latest(rec, "/world/trails", "LineStrips3D:colors", tick) or []
    plans = _latest(rec, "/world/plan", "LineStrips3D:strips", tick) or []
    for k, name in enumerate(names):
        col = _colour(tcols[k]) if k < len(tcols) else "k"
        pos = _latest(rec, f"/world/drones/{name}", "Transform3D:translation", tick)
        if pos:
            ax.scatter(*np.asarray(pos[0]), color=col, s=30, depthshade=False)
        if k < len(trails):
            tr = np.asarray(trails[k])
            ax.plot(tr[:, 0], tr[:, 1], tr[:, 2], color=col, lw=1.2)
        if k < len(plans):
            pl = np.asarray(plans[k])
            ax.plot(pl[:, 0], pl[:, 1], pl[:, 2], color=col, lw=2.5, alpha=0.6)
    ax.set_title(f"/world at tick {tick}", fontsize=9)
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)
    ax.set_zlabel("z (m)", fontsize=7)
    ax.tick_params(labelsize=6)
    if curve:
        lo, hi = c.min(axis=0), c.max(axis=0)
        mid, half = (lo + hi) / 2, float(np.max(hi - lo)) / 2 * 1.15
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(max(0.0, mid[2] - half), mid[2] + half)
    ax.view_init(elev=25, azim=-55)
    # The velocity plane (logged with -v_y: flipped back here).
    name = f"agent_{agent}"
    ax2 = fig.add_subplot(1, 3, 2)
    bound = _latest(rec, f"/velocity/{name}/bound", "LineStrips2D:strips", tick)
    if bound:
        b = np.asarray(bound[0])
        ax2.plot(b[:, 0], -b[:, 1], color="0.6", lw=1.0, label="|v| = v_max")
    for seg in _latest(rec, f"/velocity/{name}/halfplanes", "LineStrips2D:strips", tick) or []:
        s_ = np.asarray(seg)
        ax2.plot(s_[:, 0], -s_[:, 1], color=(0.78, 0.24, 0.24), lw=1.5)
    o = _latest(rec, f"/velocity/{name}/normals", "Arrows2D:origins", tick) or []
    v = _latest(rec, f"/velocity/{name}/normals", "Arrows2D:vectors", tick) or []
    for a, d in zip(o, v):
        ax2.annotate("", xy=(a[0] + d[0], -(a[1] + d[1])), xytext=(a[0], -a[1]),
                     arrowprops=dict(arrowstyle="->", color=(0.78, 0.24, 0.24), lw=1.0))
    vec = _latest(rec, f"/velocity/{name}/velocity", "Arrows2D:vectors", tick) or []
    lab = _latest(rec, f"/velocity/{name}/velocity", "Arrows2D:labels", tick) or []
    cols = _latest(rec, f"/velocity/{name}/velocity", "Arrows2D:colors", tick) or []
    for k, d in enumerate(vec):
        col = _colour(cols[k]) if k < len(cols) else "k"
        ax2.annotate("", xy=(d[0], -d[1]), xytext=(0, 0),
                     arrowprops=dict(arrowstyle="-|>", color=col, lw=1.6))
        ax2.plot([], [], color=col, lw=1.6, label=lab[k] if k < len(lab) else "")
    # Zoomed on the velocities (the speed limit may lie far outside them).
    vmax = float(np.max(np.abs(np.asarray(bound[0])))) if bound else 0.5
    reach = min(1.3 * vmax, max(0.2, 2.5 * max((float(np.hypot(*d)) for d in vec),
                                                default=0.0)))
    ax2.set_xlim(-reach, reach)
    ax2.set_ylim(-reach, reach)
    ax2.set_aspect("equal")
    ax2.axhline(0, color="0.85", lw=0.5)
    ax2.axvline(0, color="0.85", lw=0.5)
    ax2.set_xlabel("v_x (m/s)", fontsize=8)
    ax2.set_ylabel("v_y (m/s)", fontsize=8)
    ax2.tick_params(labelsize=7)
    ax2.legend(fontsize=7, loc="lower left")
    ax2.set_title(f"/velocity/{name}: ORCA half-planes (red: boundary, arrow: allowed side)",
                  fontsize=8)
    ax3 = fig.add_subplot(1, 3, 3)
    for m in metrics:
        pts = [(t, row["Scalars:scalars"][0]) for t, row in rec.get(f"/metrics/{m}", [])
               if t is not None and row.get("Scalars:scalars")]
        if pts:
            t_, y_ = np.asarray(pts).T
            ax3.plot(t_, y_, lw=1.2, label=m)
    ax3.axvline(tick, color="0.4", lw=0.8, ls="--")
    ax3.set_xlabel("tick", fontsize=8)
    ax3.tick_params(labelsize=7)
    ax3.legend(fontsize=7)
    ax3.set_title("/metrics", fontsize=9)
    fig.tight_layout()
    fig.savefig(out_png)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="Draw a Rerun recording's content at one tick.")
    ap.add_argument("recording", help="a .rrd file (python -m bullet_swarm.run ... --rerun)")
    ap.add_argument("--tick", type=int, default=150, help="the control tick drawn")
    ap.add_argument("--agent", type=int, default=0, help="whose velocity plane is drawn")
    ap.add_argument("--out", default="rerun_still.png", help="the PNG written")
    args = ap.parse_args(argv)
    extras.require_or_exit("plots", "docs/make_rerun_still.py")
    stills(args.recording, args.tick, args.out, agent=args.agent)


if __name__ == "__main__":
    main()

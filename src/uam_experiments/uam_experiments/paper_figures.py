"""The paper's section-3 figures from stored runs (matplotlib, Agg backend, PNG and one GIF).

Each function takes plain arrays (what the stored runs hold) and an output path, draws one file
and returns its path. Geometry comes from ``uam_common.airspace.Airspace`` (hexagons and
triangular sub-cells drawn from its vertices, never re-derived here).
"""

from collections.abc import Collection, Iterable, Sequence
import pathlib
from typing import Any, TYPE_CHECKING

import matplotlib

matplotlib.use('Agg')
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from uam_common.airspace import Airspace

STRATEGY_STYLE = {'baseline': {'color': '#d62728', 'marker': 'o', 'label': 'baseline (ORCA only)'},
                  'guidance': {'color': '#1f77b4', 'marker': 's',
                               'label': 'proposed (guidance + ORCA)'}}
DPI = 100


def _save(fig: 'Figure', out_path: str | pathlib.Path) -> pathlib.Path:
    out_path = pathlib.Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=DPI)
    plt.close(fig)
    return out_path


def layer_offsets(airspace: 'Airspace', gap_m: float = 300.0) -> np.ndarray:
    """(L, 2) plan offsets that draw the layers side by side [m]."""
    extent = np.ptp(airspace.centres[:, 0]) + 2 * airspace.region_radius_m
    return np.array([[layer * (extent + gap_m), 0.0] for layer in range(airspace.n_layers)])


def draw_regions(ax: 'Axes', airspace: 'Airspace', values: npt.ArrayLike | None = None,
                 cmap: str = 'YlOrRd', vmin: float = 0.0, vmax: float | None = None,
                 labels: bool = True, edgecolor: str = '0.55', closed: Iterable[int] = (),
                 layers: Collection[int] | None = None) -> PolyCollection | None:
    """Hexagons of the airspace (layers side by side), filled by ``values`` (R,) when given.

    Returns the PolyCollection (for a colour bar) or None.
    """
    offsets = layer_offsets(airspace)
    regions = [r for r in range(airspace.n_regions)
               if layers is None or airspace.region_layer[r] in layers]
    polys = [airspace.hexagon_vertices(r)[:, :2] + offsets[airspace.region_layer[r]]
             for r in regions]
    collection = PolyCollection(polys, edgecolors=edgecolor, linewidths=0.5)
    if values is not None:
        collection.set_array(np.asarray(values, dtype=float)[regions])
        collection.set_cmap(cmap)
        collection.set_clim(vmin, vmax if vmax is not None else max(np.nanmax(values), 1e-9))
    else:
        collection.set_facecolor('none')
    ax.add_collection(collection)
    for r in closed:
        v = airspace.hexagon_vertices(r)[:, :2] + offsets[airspace.region_layer[r]]
        ax.fill(v[:, 0], v[:, 1], facecolor='none', edgecolor='k', hatch='///', lw=1.0)
    if labels:
        for r in regions:
            c = airspace.centres[r, :2] + offsets[airspace.region_layer[r]]
            ax.text(c[0], c[1], f'R{r}', ha='center', va='center', fontsize=5, color='0.35')
    ax.set_aspect('equal')
    ax.autoscale_view()
    return collection if values is not None else None


def snapshot_means(region_accumulation: np.ndarray, dt_s: float, duration_s: float,
                   window_s: float, n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Mean regional accumulation over ``window_s`` before each of ``n`` evenly spaced times.

    Args:
        region_accumulation: (K, R) aircraft per region at each step (a run that ended early
            counts zero afterwards).
        dt_s: step [s]; duration_s: the time axis to cover [s]; window_s: averaging window [s].

    Returns:
        (times_s (n,), means (n, R)).
    """
    acc = np.asarray(region_accumulation, dtype=float)
    steps = int(round(duration_s / dt_s))
    if acc.shape[0] < steps:
        acc = np.vstack([acc, np.zeros((steps - acc.shape[0], acc.shape[1]))])
    times = duration_s * np.arange(1, n + 1) / n
    width = max(1, int(round(min(window_s, duration_s / n) / dt_s)))
    means = np.zeros((n, acc.shape[1]))
    for i, t in enumerate(times):
        end = int(round(t / dt_s))
        means[i] = acc[max(0, end - width):end].mean(axis=0)
    return times, means


def heatmap_rows(airspace: 'Airspace', rows: Sequence[tuple[str, np.ndarray]],
                 times_s: np.ndarray, window_s: float, out_path: str | pathlib.Path, title: str
                 ) -> pathlib.Path:
    """Six (or n) snapshots per row of regional accumulation on the hexagons.

    Args:
        rows: list of (label, means (n, R)).
        times_s: (n,) end of each averaging window [s].
    """
    n = len(times_s)
    wide = airspace.n_layers > 1
    fig, axes = plt.subplots(len(rows), n, figsize=(n * (2.6 if wide else 1.75),
                                                    len(rows) * 1.85 + 0.6), squeeze=False)
    vmax = max(max(float(np.max(m)) for _, m in rows), 1e-6)
    image = None
    for i, (label, means) in enumerate(rows):
        for j in range(n):
            ax = axes[i, j]
            image = draw_regions(ax, airspace, means[j], vmin=0.0, vmax=vmax, labels=False)
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_visible(False)
            if i == 0 or len(rows) <= 2:
                ax.set_title(f't = {times_s[j] - window_s:.0f}-{times_s[j]:.0f} s', fontsize=7)
            if j == 0:
                ax.set_ylabel(label, fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.93, 0.97))
    cax = fig.add_axes((0.94, 0.1, 0.012, 0.8))
    fig.colorbar(image, cax=cax, label='mean aircraft in region')  # type: ignore[arg-type]
    return _save(fig, out_path)


def mfd_panels(panels: Sequence[tuple[str, dict[str, Any]]],
               out_path: str | pathlib.Path, title: str, xlabel: str = 'accumulation N [aircraft]',
               ylabel: str = 'outflow G [aircraft/s]') -> pathlib.Path:
    """Scatter of MFD samples with fitted curves and critical points (triangles).

    Args:
        panels: list of (panel title, {series label: {'x', 'y', 'fit' (MfdFit or None),
            'style' (key of STRATEGY_STYLE or a colour)}}).
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, (panel_title, series) in zip(axes[0], panels):
        for label, item in series.items():
            style = STRATEGY_STYLE.get(item.get('style'), {'color': item.get('style', 'k'),
                                                            'marker': 'o'})
            x, y = np.asarray(item['x']), np.asarray(item['y'])
            if len(x):
                    ax.scatter(x, y, s=9, alpha=0.45, color=style['color'],
                           marker=style['marker'], label=label, edgecolors='none')
            fit = item.get('fit')
            x_max = item.get('x_max', float(np.nanmax(x)) if len(x) else 0.0)
            if fit is not None and x_max > 0:
                # The curve over the observed range only; the critical point is drawn when it
                # lies within it (a fit without a descending branch puts it far beyond).
                grid = np.linspace(0, x_max * 1.02, 200)
                ax.plot(grid, fit(grid), color=style['color'], lw=1.5,
                        label=None if len(x) else label)
                if fit.critical_x <= x_max * 1.02:
                    ax.plot([fit.critical_x], [fit.critical_y], marker='^', ms=10,
                            color=style['color'], markeredgecolor='k')
        ax.set_title(panel_title, fontsize=9)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7, loc='upper left')
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out_path)


def trajectory_panels(airspace: 'Airspace',
                      panels: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray | None,
                                             np.ndarray | None]],
                      out_path: str | pathlib.Path, title: str,
                      z_range: tuple[float, float] | None = None,
                      closed_regions: Iterable[int] = (),
                      closed_subcells: Iterable[tuple[int, int]] = (),
                      max_tracks: int | None = None) -> pathlib.Path:
    """Trajectories coloured by altitude, origins 'O' and destinations 'X'.

    Args:
        panels: list of (panel title, traj_id (M,), traj_pos (M, 3), origins (F, 3) or None,
            destinations (F, 3) or None).
        z_range: (z_lo, z_hi) of the colour scale [m] (default: the data).
        closed_subcells: (region, subcell) pairs shaded red.
        max_tracks: draw at most this many tracks per panel (evenly sampled ids).
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels) *
                                                      (1.9 if airspace.n_layers > 1 else 1)
                                                      + 1.0, 5.0), squeeze=False,
                             layout='constrained')
    all_z = np.concatenate([p[2][:, 2] for p in panels if len(p[2])] or [np.zeros(1)])
    z_lo, z_hi = z_range if z_range is not None else (float(all_z.min()), float(all_z.max()))
    flat = z_hi - z_lo < 1.0          # one altitude: no colour scale to show
    if flat:
        title = f'{title} (z = {z_lo:.0f} m)'
        z_lo, z_hi = z_lo - 1.0, z_hi + 1.0
    offsets = layer_offsets(airspace)
    norm = plt.Normalize(z_lo, z_hi)
    lines = None
    for ax, (panel_title, ids, pos, origins, destinations) in zip(axes[0], panels):
        draw_regions(ax, airspace, labels=True, closed=closed_regions)
        for region, sub in closed_subcells:
            v = airspace.subcell_vertices(region, sub)[:, :2]
            ax.fill(v[:, 0], v[:, 1], color='red', alpha=0.35, lw=0)
        ids = np.asarray(ids)
        pos = np.asarray(pos, dtype=float)
        if len(ids):
            order = np.lexsort((np.arange(len(ids)), ids))
            ids, pos = ids[order], pos[order]
            uniq = np.unique(ids)
            if max_tracks is not None and len(uniq) > max_tracks:
                keep = uniq[np.linspace(0, len(uniq) - 1, max_tracks).astype(int)]
                mask = np.isin(ids, keep)
                ids, pos = ids[mask], pos[mask]
            # Draw each aircraft in the panel of the layer it is nearest to (two layers side
            # by side); a tube climb jumps panels, so its segment is dropped.
            layer = np.argmin(np.abs(pos[:, 2:3] - airspace.centres[
                np.searchsorted(airspace.region_layer, np.arange(airspace.n_layers)), 2][None]),
                axis=1) if airspace.n_layers > 1 else np.zeros(len(pos), dtype=int)
            xy = pos[:, :2] + offsets[layer]
            same = (ids[1:] == ids[:-1]) & (layer[1:] == layer[:-1])
            segments = np.stack([xy[:-1][same], xy[1:][same]], axis=1)
            lines = LineCollection(list(segments), cmap='viridis', norm=norm, linewidths=0.8,
                                   alpha=0.85)
            lines.set_array(0.5 * (pos[:-1, 2][same] + pos[1:, 2][same]))
            ax.add_collection(lines)
        if origins is not None and len(origins):
            ax.scatter(origins[:, 0], origins[:, 1], marker='o', facecolors='none',
                       edgecolors='k', s=18, lw=0.7, label='O origin')
        if destinations is not None and len(destinations):
            ax.scatter(destinations[:, 0], destinations[:, 1], marker='x', color='k', s=18,
                       lw=0.7, label='X destination')
        ax.set_title(panel_title, fontsize=9)
        ax.set_xlabel('x east [m]')
        ax.set_ylabel('y north [m]')
        ax.autoscale_view()
    if lines is not None and not flat:
        fig.colorbar(lines, ax=axes[0].tolist(), label='altitude z [m]', shrink=0.8)
    fig.suptitle(title, fontsize=10)
    return _save(fig, out_path)


def gap_plots(sizes: Sequence[int], times_ms: dict[str, tuple[npt.ArrayLike, npt.ArrayLike]],
              gaps_pct: dict[str, Sequence[npt.ArrayLike]], out_path: str | pathlib.Path
              ) -> pathlib.Path:
    """Planner comparison: computational time vs problem size and the cost gap.

    Args:
        sizes: (S,) aircraft per problem.
        times_ms: {method label: (mean (S,), std (S,))} [ms] (NaN where not run).
        gaps_pct: {label: list of per-set gap arrays, one per size} [%].
    """
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, (mean, std) in times_ms.items():
        mean, std = np.asarray(mean, dtype=float), np.asarray(std, dtype=float)
        ok = np.isfinite(mean)
        # Log axis: the lower bar is capped at 90 % of the mean (a spread larger than the mean
        # would reach zero).
        lower = np.minimum(std[ok], 0.9 * mean[ok])
        ax1.errorbar(np.asarray(sizes)[ok], mean[ok], yerr=[lower, std[ok]], marker='o',
                     capsize=3, label=f'{label} (mean ± std)')
    ax1.set_yscale('log')
    ax1.set_xlabel('problem size N [aircraft]')
    ax1.set_ylabel('computational time [ms]')
    ax1.set_title('computational time', fontsize=9)
    ax1.grid(alpha=0.3, which='both')
    ax1.legend(fontsize=7)
    width = 0.8 / max(len(gaps_pct), 1)
    for k, (label, per_size) in enumerate(gaps_pct.items()):
        positions = np.asarray(sizes, dtype=float) + (k - (len(gaps_pct) - 1) / 2) * width
        data = [np.asarray(g, dtype=float) for g in per_size]
        parts = ax2.boxplot(data, positions=positions, widths=width * 0.9, patch_artist=True,
                            showfliers=True, manage_ticks=False)
        colour = f'C{k}'
        for box in parts['boxes']:
            box.set_facecolor(colour)
            box.set_alpha(0.5)
        ax2.plot(positions, [np.mean(d) if len(d) else np.nan for d in data], marker='D',
                 color=colour, lw=1, label=f'{label} (mean)')
    ax2.axhline(1.5, color='k', ls='--', lw=1, label='paper: < 1.5 %')
    ax2.set_xticks(sizes)
    ax2.set_xlabel('problem size N [aircraft]')
    ax2.set_ylabel('cost gap to the exact optimum [%]')
    ax2.set_title('cost gap to the exact optimum of each objective', fontsize=9)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, out_path)


def path_difference(airspace: 'Airspace', exact_paths: Sequence[npt.ArrayLike],
                    fast_paths: Sequence[npt.ArrayLike], origins: npt.ArrayLike,
                    destinations: npt.ArrayLike, out_path: str | pathlib.Path, title: str
                    ) -> pathlib.Path:
    """The optimal and the approximate joint paths side by side; aircraft whose paths differ
    are drawn bold purple.
    """
    differ = [not np.allclose(np.asarray(a), np.asarray(b)) if np.shape(a) == np.shape(b)
              else True for a, b in zip(exact_paths, fast_paths)]
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    for ax, paths, panel in ((axes[0], exact_paths, 'optimal (exhaustive search)'),
                             (axes[1], fast_paths, 'approximation (fast, Alg. 4)')):
        draw_regions(ax, airspace, labels=True)
        for i, path in enumerate(paths):
            p = np.asarray(path)
            if differ[i]:
                ax.plot(p[:, 0], p[:, 1], color='#7b2cbf', lw=3.2, zorder=3)
            else:
                ax.plot(p[:, 0], p[:, 1], color='0.35', lw=1.0, zorder=2)
        ax.scatter(np.asarray(origins)[:, 0], np.asarray(origins)[:, 1], marker='o',
                   facecolors='none', edgecolors='k', s=25, zorder=4)
        ax.scatter(np.asarray(destinations)[:, 0], np.asarray(destinations)[:, 1], marker='x',
                   color='k', s=25, zorder=4)
        ax.set_title(panel, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out_path)


def no_fly_timeline(time_s: npt.ArrayLike, per_region: dict[str, np.ndarray],
                    inside: npt.ArrayLike, window: tuple[float, float],
                    out_path: str | pathlib.Path, title: str) -> pathlib.Path:
    """Accumulation of the closed regions over time and the aircraft inside them.

    Args:
        time_s: (K,) [s]; per_region: {label: (K,) accumulation}; inside: (K,) aircraft inside
            the closed regions; window: (start_s, end_s) of the closure.
    """
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    kernel = np.ones(30) / 30.0
    for label, series in per_region.items():
        ax1.plot(time_s, np.convolve(series, kernel, mode='same'), lw=1.2, label=label)
    ax2.plot(time_s, inside, color='k', lw=1.0, label='aircraft inside R0 + R1 + R4')
    for ax in (ax1, ax2):
        ax.axvspan(*window, color='red', alpha=0.12, label='closed')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc='upper left')
    ax1.set_ylabel('accumulation (30 s mean)')
    ax2.set_ylabel('aircraft inside')
    ax2.set_xlabel('simulation time [s]')
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out_path)


def subcell_picture(airspace: 'Airspace', closed_subcells: Iterable[tuple[int, int]],
                    freed_regions: Collection[int],
                    panels: Sequence[tuple[str, np.ndarray, np.ndarray,
                                           Iterable[tuple[int, int]], Iterable[int]]],
                    out_path: str | pathlib.Path, title: str) -> pathlib.Path:
    """Region division with the triangular no-fly zone (red) and the airspace it keeps usable
    compared with closing whole hexagons (green), beside sampled trajectories.
    """
    fig, axes = plt.subplots(1, 1 + len(panels), figsize=(5.0 * (1 + len(panels)), 5.0))
    ax = axes[0]
    draw_regions(ax, airspace, labels=True)
    closed = set(closed_subcells)
    for r in range(airspace.n_regions):
        for s in range(6):
            v = airspace.subcell_vertices(r, s)[:, :2]
            if (r, s) in closed:
                ax.fill(v[:, 0], v[:, 1], color='red', alpha=0.5, lw=0)
            elif r in freed_regions:
                ax.fill(v[:, 0], v[:, 1], color='green', alpha=0.3, lw=0)
            ax.plot(np.r_[v[:, 0], v[0, 0]], np.r_[v[:, 1], v[0, 1]], color='0.8', lw=0.3)
    ax.set_title('region division: closed sub-cells (red), kept usable (green)', fontsize=8)
    ax.autoscale_view()
    for ax, (panel_title, ids, pos, subcells, regions) in zip(axes[1:], panels):
        draw_regions(ax, airspace, labels=False, closed=regions)
        for r, s in subcells:
            v = airspace.subcell_vertices(r, s)[:, :2]
            ax.fill(v[:, 0], v[:, 1], color='red', alpha=0.5, lw=0)
        order = np.lexsort((np.arange(len(ids)), ids))
        ids, pos = np.asarray(ids)[order], np.asarray(pos)[order]
        for k, track in enumerate(np.split(pos, np.flatnonzero(np.diff(ids)) + 1)):
            ax.plot(track[:, 0], track[:, 1], lw=0.9, color=f'C{k % 10}')
        ax.set_title(panel_title, fontsize=8)
        ax.autoscale_view()
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out_path)


def animation_gif(airspace: 'Airspace',
                  panels: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]],
                  dt_s: float, out_path: str | pathlib.Path, title: str, frames: int = 60,
                  fps: int = 6, closures: Sequence[tuple[Iterable[int], float, float]] = ()
                  ) -> pathlib.Path:
    """Animated view of runs side by side: aircraft over the hexagons, coloured by altitude.

    Args:
        panels: list of (panel title, traj_step (M,), traj_id (M,), traj_pos (M, 3)).
        dt_s: step [s].
        closures: (region_ids, start_s, end_s) shown shaded while closed.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter
    last = max((int(np.max(p[1])) for p in panels if len(p[1])), default=0)
    chosen = np.unique(np.linspace(0, last, frames).astype(int))
    wide = 1.9 if airspace.n_layers > 1 else 1.0
    fig, axes = plt.subplots(1, len(panels), figsize=(4.3 * wide * len(panels) + 0.8, 4.6),
                             squeeze=False, layout='constrained')
    z_lo, z_hi = float(airspace.layer_z_min_m.min()), float(airspace.layer_z_max_m.max())
    if z_hi <= z_lo:
        z_lo, z_hi = z_lo - 1, z_hi + 1
    offsets = layer_offsets(airspace)
    layer_z = airspace.centres[np.searchsorted(airspace.region_layer,
                                               np.arange(airspace.n_layers)), 2]
    artists = []
    for ax, (panel_title, steps, _, pos) in zip(axes[0], panels):
        draw_regions(ax, airspace, labels=False)
        ax.set_xticks([])
        ax.set_yticks([])
        scatter = ax.scatter([], [], s=7, c=[], cmap='viridis', vmin=z_lo, vmax=z_hi)
        patches = []
        for regions, _, _ in closures:
            for r in regions:
                v = airspace.hexagon_vertices(r)[:, :2]
                (patch,) = ax.fill(v[:, 0], v[:, 1], facecolor='red', alpha=0.25,
                                   visible=False)
                patches.append(patch)
        steps = np.asarray(steps)
        by_step = {int(k): np.asarray(pos, dtype=float)[steps == k] for k in chosen}
        artists.append((ax, panel_title, scatter, patches, by_step))
    fig.colorbar(artists[0][2], ax=axes[0].tolist(), label='altitude z [m]', shrink=0.8)
    fig.suptitle(title, fontsize=9)

    def update(k: int) -> list['Artist']:
        out: list[Artist] = []
        t = k * dt_s
        closed_now = any(start <= t < end for _, start, end in closures)
        for ax, panel_title, scatter, patches, by_step in artists:
            p = by_step[int(k)]
            if airspace.n_layers > 1 and len(p):
                layer = np.argmin(np.abs(p[:, 2:3] - layer_z[None]), axis=1)
                xy = p[:, :2] + offsets[layer]
            else:
                xy = p[:, :2]
            scatter.set_offsets(xy if len(p) else np.zeros((0, 2)))
            scatter.set_array(p[:, 2] if len(p) else np.zeros(0))
            for patch in patches:
                patch.set_visible(closed_now)
            ax.set_title(f'{panel_title}\nt = {t:.0f} s, {len(p)} aircraft', fontsize=8)
            out += [scatter, *patches]
        return out

    # Lay the figure out once, on the first frame, and keep that layout for every frame: the
    # constrained layout, redone per frame, was half the GIF's drawing time.
    update(int(chosen[0]))
    fig.canvas.draw()
    fig.set_layout_engine('none')
    anim = FuncAnimation(fig, update, frames=chosen, blit=False)
    out_path = pathlib.Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(out_path, writer=PillowWriter(fps=fps), dpi=65)
    plt.close(fig)
    return out_path

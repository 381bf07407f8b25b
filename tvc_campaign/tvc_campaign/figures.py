"""The figures of a campaign: the error envelope, the headline metrics' histograms, each metric
against each dispersed parameter and the pass rate by tenths of each."""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from tvc_core.params import ChannelConfig
from tvc_core.plots import pyplot
from tvc_core.spec import SPECS

__all__ = ['save_campaign_figures', 'CAMPAIGN_FIGURES']

CAMPAIGN_FIGURES = ('envelope.png', 'histograms.png', 'sensitivity_<metric>.png',
                    'pass_rate.png')


def _unit(section: str, name: str) -> str:
    fields = {f.name: f for f in dataclasses.fields(getattr(ChannelConfig(), section))}
    return fields[name].metadata.get('unit', '')


def _spec_bound(scenario: str, metric: str) -> float | None:
    return next((bound for key, _, bound in SPECS.get(scenario, []) if key == metric), None)


def save_campaign_figures(rows: list[dict], envelopes: dict, spec, out_dir: str, *,
                          metrics: tuple, window_s: float) -> list[str]:
    """The figures of a campaign (:mod:`tvc_campaign.campaign`): the error envelope over time
    (percentile bands of every run and channel, one panel per controller; ``envelopes``:
    controller -> (runs, channels, windows of ``window_s``) of the largest abs error),
    histograms of the headline ``metrics`` (keys of ``rows``), each of the first three
    against each dispersed parameter, and the share of runs meeting the specification by
    tenths of each dispersed parameter; the paths written."""
    plt = pyplot()
    os.makedirs(out_dir, exist_ok=True)
    controllers = list(spec.controllers)
    colours = {c: f'C{i}' for i, c in enumerate(controllers)}
    paths = []

    def finish(fig, name: str, title: str) -> None:
        fig.suptitle(title)
        fig.tight_layout()
        path = os.path.join(out_dir, name)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    runs = len({r['run'] for r in rows})
    what = f'{spec.scenario}, {runs} runs'
    # the envelope: |error| of every run and channel, largest in each window
    fig, axes = plt.subplots(1, len(controllers), figsize=(6.0 * len(controllers), 3.8),
                             squeeze=False, sharey=True)
    bound = _spec_bound(spec.scenario, 'max_abs_error_deg')
    for ax, ctrl in zip(axes[0], controllers):
        env = envelopes.get(ctrl)
        if env is None or not env.size:
            continue
        traces = env.reshape(-1, env.shape[-1]).astype(float)
        t = np.arange(traces.shape[1]) * window_s
        floor = 1e-5
        levels = (1, 5, 50, 95, 99)
        q = dict(zip(levels, np.maximum(np.percentile(traces, levels, axis=0), floor)))
        ax.fill_between(t, q[1], q[99], color=colours[ctrl], alpha=0.18, lw=0,
                        label='1-99 %')
        ax.fill_between(t, q[5], q[95], color=colours[ctrl], alpha=0.35, lw=0,
                        label='5-95 %')
        ax.plot(t, q[50], color=colours[ctrl], lw=1.0, label='median')
        ax.plot(t, np.maximum(np.max(traces, axis=0), floor), 'k', lw=0.6, alpha=0.7,
                label='max')
        if bound is not None:
            ax.axhline(bound, color='C3', ls='--', lw=1.0, label=f'spec {bound:g} deg')
        ax.set_yscale('log')
        ax.set_title(f'{ctrl} ({traces.shape[0]} channel runs)')
        ax.set_xlabel('time [s]')
        ax.grid(True, which='both', alpha=0.25)
        ax.legend(loc='lower right', fontsize=7, ncol=2)
    axes[0][0].set_ylabel(f'|error| [deg], max per {window_s * 1e3:g} ms')
    finish(fig, 'envelope.png', f'{what}: tracking error envelope')

    # histograms of the headline metrics, every controller on the same draws
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        values = {c: np.array([r[metric] for r in rows if r['controller'] == c
                               and r[metric] is not None], dtype=float) for c in controllers}
        every = np.concatenate([v for v in values.values() if v.size] or [np.zeros(1)])
        edges = np.linspace(every.min(), every.max(), 41) if np.ptp(every) > 0 else 20
        for ctrl, v in values.items():
            if v.size:
                ax.hist(v, bins=edges, color=colours[ctrl], alpha=0.55, label=ctrl)
        b = _spec_bound(spec.scenario, metric)
        if b is not None:
            ax.axvline(b, color='C3', ls='--', lw=1.0, label=f'spec {b:g}')
        ax.set_xlabel(metric)
        ax.set_ylabel('runs')
        ax.grid(True, alpha=0.25)
        if ax.get_legend_handles_labels()[0]:     # a metric the scenario leaves undefined
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, 'undefined in every run', ha='center', va='center',
                    transform=ax.transAxes, fontsize=8)
    finish(fig, 'histograms.png', f'{what}: headline metrics (worst channel of each run)')

    # each metric against each dispersed parameter: one figure per metric, angles in deg
    params = [d.key for d in spec.dispersions]
    angles = {d.key for d in spec.dispersions if _unit(d.section, d.name) == 'rad'}
    columns = min(5, max(1, len(params)))
    grid_rows = -(-len(params) // columns)
    for metric in metrics[:3] if params else ():
        b = _spec_bound(spec.scenario, metric)
        fig, axes = plt.subplots(grid_rows, columns, figsize=(3.3 * columns, 2.6 * grid_rows),
                                 squeeze=False, sharey=True)
        for ax in axes.flat[len(params):]:
            ax.set_visible(False)
        for ax, key in zip(axes.flat, params):
            for ctrl in controllers:
                mine = [r for r in rows if r['controller'] == ctrl and r[metric] is not None]
                levels = sorted({str(q[key]) for q in rows})
                unit = np.degrees(1.0) if key in angles else 1.0
                x = [levels.index(r[key]) if isinstance(r[key], str) else float(r[key]) * unit
                     for r in mine]
                ax.plot(x, [r[metric] for r in mine], '.', ms=2.5, alpha=0.5,
                        color=colours[ctrl], label=ctrl)
            if b is not None:
                ax.axhline(b, color='C3', ls='--', lw=0.8, label=f'spec {b:g}')
            part, name = key.split('.', 1)
            ax.set_title(f'{part}: {name}' + (' [deg]' if key in angles else ''), fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, alpha=0.25)
        for row in axes:
            row[0].set_ylabel(metric, fontsize=8)
        axes[0][0].legend(fontsize=7, markerscale=3)
        finish(fig, f'sensitivity_{metric}.png', f'{what}: {metric} against each dispersed '
               'parameter (worst channel of each run)')

    # where each controller breaks, whatever the scenario's lines: the share of runs that met
    # the specification in each tenth of a parameter's draws (each level of a choice)
    if params:
        fig, axes = plt.subplots(grid_rows, columns, figsize=(3.3 * columns, 2.6 * grid_rows),
                                 squeeze=False, sharey=True)
        for ax in axes.flat[len(params):]:
            ax.set_visible(False)
        for ax, key in zip(axes.flat, params):
            unit = np.degrees(1.0) if key in angles else 1.0
            for ctrl in controllers:
                mine = [r for r in rows if r['controller'] == ctrl]
                if not mine:
                    continue
                if isinstance(mine[0][key], str):
                    levels = sorted({r[key] for r in mine})
                    x = np.arange(len(levels), dtype=float)
                    y = [np.mean([r['pass'] for r in mine if r[key] == v]) for v in levels]
                    ax.set_xticks(x, levels, fontsize=7)
                else:
                    values = np.array([float(r[key]) for r in mine]) * unit
                    passed = np.array([bool(r['pass']) for r in mine])
                    edges = np.unique(np.quantile(values, np.linspace(0.0, 1.0, 11)))
                    where = np.clip(np.searchsorted(edges, values, side='right') - 1, 0,
                                    max(0, len(edges) - 2))
                    x = [float(np.mean(values[where == i])) for i in range(len(edges) - 1)
                         if np.any(where == i)]
                    y = [float(np.mean(passed[where == i])) for i in range(len(edges) - 1)
                         if np.any(where == i)]
                ax.plot(x, np.multiply(y, 100.0), 'o-', ms=3, color=colours[ctrl], label=ctrl)
            part, name = key.split('.', 1)
            ax.set_title(f'{part}: {name}' + (' [deg]' if key in angles else ''), fontsize=8)
            ax.set_ylim(-5, 105)
            ax.tick_params(labelsize=7)
            ax.grid(True, alpha=0.25)
        for row in axes:
            row[0].set_ylabel('spec met [% of runs]', fontsize=8)
        axes[0][0].legend(fontsize=7)
        finish(fig, 'pass_rate.png', f'{what}: runs meeting the specification, by tenths of '
               'each dispersed parameter')
    return paths

"""Figures of a run like the paper's Figs. 4-10, drawn from :class:`~tvc_core.sim.ChannelRun`s.

``tvc sim --out`` and ``tvc report --out`` both call :func:`save_figures`, so a run and its bag
give the same pictures. Matplotlib runs headless (Agg): :func:`pyplot`.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ['save_figures', 'FIGURES', 'pyplot']

FIGURES = ('tracking.png', 'error.png', 'control.png', 'friction.png', 'adaptive.png')


def pyplot():
    """matplotlib.pyplot on the headless Agg backend (figures are only ever written)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def save_figures(channels: dict, out_dir: str, title: str = '') -> list[str]:
    """Write the five figures for ``channels`` (name -> ChannelRun) into ``out_dir``."""
    plt = pyplot()
    os.makedirs(out_dir, exist_ok=True)
    names = list(channels)
    paths = []

    def figure(rows: int = 1):
        return plt.subplots(rows, len(names), figsize=(6.0 * len(names), 3.2 * rows),
                            squeeze=False, sharex=True)

    def finish(fig, fname: str, suptitle: str) -> None:
        fig.suptitle(f'{title} {suptitle}'.strip())
        fig.tight_layout()
        path = os.path.join(out_dir, fname)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    # Fig. 4a / 5b / 8: reference and nozzle angle
    fig, axes = figure()
    for ax, name in zip(axes[0], names):
        r = channels[name]
        ax.plot(r.t, np.degrees(r.ref[:, 0]), 'k--', lw=1.2, label='reference')
        ax.plot(r.t, np.degrees(r.state[:, 2]), 'C0', lw=1.0, label='nozzle angle')
        ax.set_title(name)
        ax.set_ylabel('angle [deg]')
        ax.set_xlabel('time [s]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    finish(fig, 'tracking.png', 'reference and nozzle angle')

    # Fig. 5b lower: error
    fig, axes = figure(2)
    for col, name in enumerate(names):
        r = channels[name]
        err = np.degrees(r.ref[:, 0] - r.state[:, 2])
        axes[0][col].plot(r.t, err, 'C3', lw=0.8)
        axes[0][col].set_ylabel('angle error [deg]')
        axes[0][col].set_title(name)
        axes[1][col].plot(r.t, (r.ref[:, 0] - r.state[:, 2]) * r.moment_arm_m * 1e3, 'C3',
                          lw=0.8)
        axes[1][col].set_ylabel('linear error H (th_ref - th_n) [mm]')
        axes[1][col].set_xlabel('time [s]')
        for ax in axes[:, col]:
            ax.grid(True, alpha=0.3)
    finish(fig, 'error.png', 'tracking error')

    # Figs. 4b, 7, 10: control effort
    fig, axes = figure()
    for ax, name in zip(axes[0], names):
        r = channels[name]
        ax.plot(r.t, r.applied_nm, 'C2', lw=0.8, label='motor torque u')
        lim = r.torque_limit_nm
        ax.axhline(lim, color='k', ls=':', lw=0.8)
        ax.axhline(-lim, color='k', ls=':', lw=0.8, label=f'limit +-{lim:g} N m')
        ax.set_title(name)
        ax.set_ylabel('torque [N m]')
        ax.set_xlabel('time [s]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
        sec = ax.secondary_yaxis('right', functions=(
            lambda u, kt=r.torque_constant_nm_per_a: u / kt,
            lambda i, kt=r.torque_constant_nm_per_a: i * kt))
        sec.set_ylabel('current [A]')
    finish(fig, 'control.png', 'control effort')

    # Figs. 6a, 9a: estimated and true friction
    fig, axes = figure()
    for ax, name in zip(axes[0], names):
        r = channels[name]
        ax.plot(r.t, r.friction_nm, 'k--', lw=1.0, label='true Fn')
        est = r.internals.get('friction_estimate_nm')
        if est is not None and np.any(np.isfinite(est)):
            ax.plot(r.t, est, 'C1', lw=0.9, label='estimated Fn (fuzzy)')
        if np.any(r.disturbance_nm != 0.0):
            ax.plot(r.t, r.disturbance_nm, 'C4', lw=0.8, alpha=0.7, label='disturbance w')
        ax.set_title(name)
        ax.set_ylabel('torque at nozzle [N m]')
        ax.set_xlabel('time [s]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    finish(fig, 'friction.png', 'friction estimate')

    # Fig. 6b: adaptive parameters
    fig, axes = figure(2)
    for col, name in enumerate(names):
        r = channels[name]
        g1 = r.internals.get('gamma1_nm')
        ax = axes[0][col]
        if g1 is not None and np.any(np.isfinite(g1)):
            ax.plot(r.t, g1, 'C0', lw=0.9)
        ax.set_ylabel('gamma1_hat [N m]')
        ax.set_title(name)
        ax = axes[1][col]
        if r.adaptive.size:
            ax.plot(r.t[:len(r.adaptive)], r.adaptive, lw=0.6)
        ax.set_ylabel('fuzzy consequents rho [N m]')
        ax.set_xlabel('time [s]')
        for a in axes[:, col]:
            a.grid(True, alpha=0.3)
    finish(fig, 'adaptive.png', 'adaptive parameters')
    return paths

"""Dated measurement files under docs/measurements/, written by the benchmark scripts.

Each file carries what a figure needs to be read: the commit it was measured on (and whether
the tree had uncommitted changes), the machine (CPU model, cores, kernel), the Python build
(version, executable, PGO/LTO, libpython shared or linked in), the load average at the start
and at the end, the command, and the figures. ``record()`` writes two files of one stem:
``<name>-YYYY-MM-DD.json`` (everything, for a program) and ``.md`` (for a reader, linked from
the docs); a second measurement of the same name on the same day gets ``-2``, ``-3``, ...

    started = measurements.start()            # before the first figure is taken
    ...
    measurements.record('bench', started, figures, markdown_body)
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from pathlib import Path
import platform
import shlex
import subprocess
import sys
import sysconfig
import time

ROOT = Path(__file__).resolve().parents[1]
DIRECTORY = ROOT / 'docs' / 'measurements'


def _git(*args: str) -> str:
    try:
        return subprocess.run(['git', *args], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ''


def _relative(text: str) -> str:
    """Paths of this checkout as relative ones: a measurement names no machine's directories."""
    return text.replace(str(ROOT) + os.sep, '').replace(str(ROOT), '.')


def _cpu_model() -> str:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def _libpython_shared() -> bool:
    """Whether this process runs libpython as a shared library (slower calls than one linked
    into the executable; Debian's and pyenv's builds differ here)."""
    try:
        with open('/proc/self/maps', encoding='utf-8') as f:
            return any('libpython' in line for line in f)
    except OSError:
        return bool(sysconfig.get_config_var('Py_ENABLE_SHARED'))


def python_build() -> dict:
    config = sysconfig.get_config_var('CONFIG_ARGS') or ''
    return {'implementation': platform.python_implementation(),
            'version': platform.python_version(),
            'executable': _relative(os.path.realpath(sys.executable)),
            'compiler': platform.python_compiler(),
            # as sysconfig records them; a distribution may optimise (PGO) outside these flags
            'configure_flags': [f for f in ('--enable-optimizations', '--with-lto',
                                            '--enable-shared') if f in config],
            'libpython_shared': _libpython_shared()}


def start() -> dict:
    """What is known before the first figure: the time, the commit, the machine, the load."""
    status = _git('status', '--porcelain', '--untracked-files=no')
    python = sys.executable
    if python.startswith(str(ROOT)):
        python = os.path.relpath(python, ROOT)
    commit = {'sha': _git('rev-parse', 'HEAD'),
              'branch': _git('rev-parse', '--abbrev-ref', 'HEAD'),
              'uncommitted_changes': bool(status)}
    return {'started_utc': _dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'),
            't0': time.monotonic(),
            'script': _relative(os.path.abspath(sys.argv[0])),
            'command': _relative(shlex.join([python, *sys.argv])),
            'commit': commit,
            'machine': {'cpu_model': _cpu_model(), 'cores': os.cpu_count(),
                        'system': f'{platform.system()} {platform.release()}',
                        'machine': platform.machine(), 'python': python_build(),
                        'loadavg_1_5_15_at_start': list(os.getloadavg())}}


def header(name: str, started: dict, finished: dict) -> str:
    c, m = started['commit'], started['machine']
    p = m['python']
    flags = ' '.join(p['configure_flags']) or 'none of --enable-optimizations, --with-lto'
    build = f'configured with {flags}'
    lib = 'libpython shared' if p['libpython_shared'] else 'libpython linked in'
    load0 = ' '.join(f'{v:.2f}' for v in m['loadavg_1_5_15_at_start'])
    load1 = ' '.join(f'{v:.2f}' for v in finished['loadavg_1_5_15_at_end'])
    sha = c['sha'][:12] + (' (with uncommitted changes)' if c['uncommitted_changes'] else '')
    return '\n'.join([
        f'# {name}, {started["started_utc"][:10]}', '',
        f'Written by `{started["script"]}`; '
        'regenerate rather than edit. The figures are of this commit, this machine and this '
        'load: compare like with like.', '',
        '| | |', '|---|---|',
        f'| command | `{started["command"]}` |',
        f'| commit | `{sha}` ({c["branch"]}) |',
        f'| started | {started["started_utc"]}, took {finished["took_s"]:.0f} s |',
        f'| machine | {m["cpu_model"]}, {m["cores"]} cores, {m["system"]} {m["machine"]} |',
        f'| Python | {p["implementation"]} {p["version"]}, `{p["executable"]}`, {p["compiler"]}, '
        f'{build}; {lib} (seen in the running process) |',
        f'| load average (1, 5, 15 min) | {load0} at the start, {load1} at the end |', ''])


def _free_stem(name: str, day: str) -> Path:
    stem = DIRECTORY / f'{name}-{day}'
    n = 2
    while stem.with_suffix('.json').exists() or stem.with_suffix('.md').exists():
        stem = DIRECTORY / f'{name}-{day}-{n}'
        n += 1
    return stem


def record(name: str, started: dict, figures: dict, body: str) -> Path:
    """Write ``<name>-<date>.json`` and ``.md``; returns the path of the Markdown file."""
    finished = {'took_s': time.monotonic() - started['t0'],
                'loadavg_1_5_15_at_end': list(os.getloadavg())}
    DIRECTORY.mkdir(parents=True, exist_ok=True)
    stem = _free_stem(name, started['started_utc'][:10])
    meta = {k: v for k, v in started.items() if k != 't0'}
    data = {'name': name, **meta, **finished, 'figures': figures}
    stem.with_suffix('.json').write_text(
        _relative(json.dumps(data, indent=1, default=str)) + '\n', encoding='utf-8')
    stem.with_suffix('.md').write_text(
        _relative(header(name, started, finished) + '\n' + body.rstrip() + '\n'),
        encoding='utf-8')
    print(f'wrote {_relative(str(stem))}.md and .json', file=sys.stderr)
    return stem.with_suffix('.md')


def fmt(value) -> str:
    """A figure as a table cell: 4 significant digits, lists and dicts spelled out."""
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return f'{value:.4g}'
    if isinstance(value, dict):
        return ', '.join(f'{k}: {fmt(v)}' for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return ', '.join(fmt(v) for v in value)
    return str(value).replace('|', '/')


def runs_table(entries: list[dict]) -> str:
    """Markdown table of several runs of one kind: a row per figure, a column per run."""
    keys: list[str] = []
    for e in entries:
        keys += [k for k in e if k not in keys]
    lines = ['| figure | ' + ' | '.join(f'run {i + 1}' for i in range(len(entries))) + ' |',
             '|---|' + '---|' * len(entries)]
    lines += [f'| {k} | ' + ' | '.join(fmt(e.get(k)) for e in entries) + ' |' for k in keys]
    return '\n'.join(lines)


def cases_table(rows: list[dict], case_key: str, heading: str, keys) -> str:
    """Markdown table of runs of several cases: a row per run, its case (``rows[i][case_key]``,
    under ``heading``) first, then the figures ``keys`` that some run has."""
    keys = [k for k in keys if any(k in r for r in rows)]
    lines = [f'| {heading} | ' + ' | '.join(keys) + ' |', '|---|' + '---|' * len(keys)]
    lines += [f'| {r[case_key]} | ' + ' | '.join(fmt(r.get(k)) for k in keys) + ' |'
              for r in rows]
    return '\n'.join(lines) + '\n'

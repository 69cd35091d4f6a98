#!/usr/bin/env python3
# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Regenerate or check the measured tables of the README and docs from their commands.

A generated table sits between ``<!-- numbers:begin NAME -->`` and ``<!-- numbers:end -->``
in a Markdown file; :data:`TABLES` says, for each NAME, the file, the header and each row's
label and ``evaluate`` command. ``--write`` runs the commands and rewrites the tables;
``--check`` runs them and exits 1 listing every row that differs from the file (nothing is
written). ``--only NAME ...`` limits either to some tables; ``--cheap`` runs only the rows
whose sets ship with the repository and take half a minute at most (the test suite checks
those) and keeps the others as the file has them.
``--list`` prints the tables and their commands. ``evaluate`` is deterministic on a given
machine (same weights, same images: the same numbers every run).

Example: ``python scripts/docs_numbers.py --check --cheap``.
"""

import argparse
from dataclasses import dataclass
import json
from pathlib import Path
import re
import subprocess
import sys
import tempfile

ROOT = Path(__file__).resolve().parents[1]
RESULTS_HEADER = (
    '| set | mode | AUC ADD-S | ADD-S < 10 % | ADD(-S) < 10 % | flips > 90 deg % | '
    '> 20 deg % | median rot. change, deg | jitter median / RMS, mm |',
    '|---|---|---|---|---|---|---|---|---|')
OBJECTS_HEADER = (
    '| set | with the network: AUC ADD-S / ADD(-S) < 10 % | `--no-network`: AUC ADD-S / '
    'ADD(-S) < 10 % |',
    '|---|---|---|')
MASKS_HEADER = (
    '| masks | AUC ADD-S | ADD-S < 10 % | ADD(-S) < 10 % | instances answered % | '
    'flips > 90 deg % |',
    '|---|---|---|---|---|---|')
COLOUR_HEADER = (
    '| object | ADD(-S) < 10 %: depth, frame by frame | colour, frame by frame | depth, '
    'tracking | colour, tracking | AUC ADD-S tracking: depth / colour |',
    '|---|---|---|---|---|---|')
REAL = 'data/ycbv_real_video'
SEED7 = '/tmp/seq_seed7'
SEED7_RENDER = ('scripts/render_ycbv_bop.py', '--output', SEED7, '--scenes', '3',
                '--frames-per-scene', '30', '--objects', '5', '5', '--sequence', '--scale',
                '0.5', '--seed', '7', '--all-models')


@dataclass(frozen=True)
class Row:
    """One set of a generated table.

    Attributes:
        label: the set's first cell.
        modes: tuple of (mode, evaluate arguments); each mode's cells are its ``evaluate``
            summary's numbers (:func:`format_cells`).
        cheap: the set ships with the repository and its commands take half a minute at
            most (the test suite checks these rows).
        prepare: a script and its arguments that make the set first (or None).

    """

    label: str
    modes: tuple
    cheap: bool = True
    prepare: tuple = None


@dataclass(frozen=True)
class Table:
    """One generated table.

    Attributes:
        file: Markdown file, relative to the repository root.
        header: its two header lines.
        rows: tuple of Row.
        kind: 'results' (a line per mode, temporal columns), 'objects' (a line per set,
            the modes side by side), 'masks' (a line per set, one mode: accuracy, the
            instances answered and the flips) or 'colour' (one set: a line per object and
            the mean, each mode's ADD(-S) side by side, then the AUC of modes 3 and 4).

    """

    file: str
    header: tuple
    rows: tuple
    kind: str

    def row_lines(self, row):
        """Return how many lines ``row`` takes (None: as many as the set has objects)."""
        if self.kind == 'colour':
            return None
        return 1 if self.kind in ('objects', 'masks') else len(row.modes)


def _pair(dataset, extra=()):
    """Return the (tracking, frame by frame) modes of ``dataset``."""
    base = ('--dataset', dataset) + tuple(extra)
    return (('tracking', base + ('--sequence',)), ('frame by frame', base))


def _with_network(dataset):
    """Return the (network, mesh only) modes of ``dataset``."""
    return (('network', ('--dataset', dataset)),
            ('mesh only', ('--dataset', dataset, '--no-network')))


def _masks(*extra):
    """Return the one tracking mode of the real frames with ``extra`` mask arguments."""
    return (('tracking', ('--dataset', REAL, '--sequence') + extra),)


def _colour_modes():
    """Return the four modes of the colour table: depth, colour; frame by frame, tracking."""
    base = ('--dataset', REAL)
    return (('depth, frame by frame', base), ('colour, frame by frame', base + ('--color',)),
            ('depth, tracking', base + ('--sequence',)),
            ('colour, tracking', base + ('--sequence', '--color')))


TABLES = {
    'results': Table('README.md', RESULTS_HEADER, (
        Row(f'real YCB-V frames `{REAL}` (60 images, 260 instances)', _pair(REAL),
            cheap=False),  # 1.5 minutes a mode on the shared CPU
        Row(f'rendered held-out sequence `{SEED7}` (90 images, 450 instances)', _pair(SEED7),
            cheap=False, prepare=SEED7_RENDER),
        Row('rendered `data/demo_sequence` (30 images, 150 instances)',
            _pair('data/demo_sequence'), cheap=False)),  # 40 s a mode
        'results'),
    'boxes': Table('docs/ros_system.md', RESULTS_HEADER, (
        Row(f'real YCB-V frames `{REAL}`, boxes from the ground-truth masks moved by up to '
            '10 % (`--boxes --box-jitter 0.1 --seed 0`)',
            _pair(REAL, ('--boxes', '--box-jitter', '0.1', '--seed', '0')), cheap=False),),
        'results'),
    'masks': Table('docs/tracking.md', MASKS_HEADER, (
        Row('every image (`--mask-every 1`)', _masks(), cheap=False),
        Row('every 5th image (`--mask-every 5`)', _masks('--mask-every', '5'), cheap=False),
        Row('every 10th image (`--mask-every 10`)', _masks('--mask-every', '10'), cheap=False),
        Row('each dropped with probability 0.2 (`--mask-drop 0.2 --seed 0`)',
            _masks('--mask-drop', '0.2', '--seed', '0'), cheap=False),
        Row("a segmentation network's errors (`--mask-noise --seed 0`)",
            _masks('--mask-noise', '--seed', '0'), cheap=False)), 'masks'),
    'colour': Table('README.md', COLOUR_HEADER, (Row(REAL, _colour_modes(), cheap=False),),
                    'colour'),
    'colour_card': Table('models/ycbv_default/README.md', COLOUR_HEADER,
                         (Row(REAL, _colour_modes(), cheap=False),), 'colour'),
    'objects': Table('docs/objects.md', OBJECTS_HEADER, (
        Row(f'real YCB-V frames `{REAL}` (260 instances, ground-truth masks)',
            _with_network(REAL), cheap=False),
        Row('rendered YCB-V (`scripts/render_ycbv_bop.py --output /tmp/ycbv_r --scenes 10 '
            '--frames-per-scene 3 --seed 41`, 113 instances)', _with_network('/tmp/ycbv_r'),
            cheap=False, prepare=('scripts/render_ycbv_bop.py', '--output', '/tmp/ycbv_r',
                                  '--scenes', '10', '--frames-per-scene', '3', '--seed', '41')),
        Row('the bundled real frames `data/real_video` (40 instances)',
            _with_network('data/real_video'))), 'objects'),
}


_runs = {}  # evaluate arguments -> summary: a command two tables share runs once


def run_evaluate(arguments, folder):
    """Run ``python -m cloudaae_ros evaluate`` and return its JSON summary (dict)."""
    if tuple(arguments) in _runs:
        return _runs[tuple(arguments)]
    out = Path(folder) / f'run{len(list(Path(folder).iterdir()))}.csv'
    cmd = [sys.executable, '-m', 'cloudaae_ros', 'evaluate', *arguments, '--output', str(out),
           '--quiet']
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f'{" ".join(cmd)} failed ({run.returncode}):\n{run.stderr[-2000:]}')
    _runs[tuple(arguments)] = json.loads(out.with_suffix('.json').read_text())
    return _runs[tuple(arguments)]


def format_cells(summary, kind):
    """Return the table cells (list of str) of one ``evaluate`` summary."""
    mean = summary['mean']
    if kind == 'objects':
        return [f"{mean['auc_adds']:.1f} / {mean['accuracy']:.1f} %"]
    if kind == 'masks':
        temporal = (summary.get('temporal') or {}).get('pooled') or {'flips': 0.0}
        return [f"{mean['auc_adds']:.1f}", f"{mean['accuracy_adds']:.1f}",
                f"{mean['accuracy']:.1f}",
                f"{100.0 * mean['estimated'] / max(mean['instances'], 1):.1f}",
                f"{temporal['flips']:.1f}"]
    cells = [f"{mean['auc_adds']:.1f}", f"{mean['accuracy_adds']:.1f}",
             f"{mean['accuracy']:.1f}"]
    temporal = (summary.get('temporal') or {}).get('pooled')
    if not temporal:
        return cells + ['-'] * 5
    return cells + [f"{temporal['flips']:.1f}", f"{temporal['over_large']:.1f}",
                    f"{temporal['median_rotation_deg']:.2f}",
                    f"{temporal['median_translation_mm']:.2f} / "
                    f"{temporal['rms_translation_mm']:.2f}"]


def row_lines(table, row, folder, log=print):
    """Run one row's commands; return its table lines."""
    if row.prepare and not Path(row.prepare[row.prepare.index('--output') + 1]).is_dir():
        log('preparing: ' + ' '.join(row.prepare))
        subprocess.run([sys.executable, *row.prepare], cwd=ROOT, check=True,
                       capture_output=True)
    if table.kind == 'colour':
        return colour_lines(row, folder, log)
    cells = []
    for mode, arguments in row.modes:
        log('evaluate ' + ' '.join(arguments))
        cells.append((mode, format_cells(run_evaluate(arguments, folder), table.kind)))
    if table.kind == 'objects':
        return ['| ' + ' | '.join([row.label] + [got[0] for _, got in cells]) + ' |']
    if table.kind == 'masks':
        return ['| ' + ' | '.join([row.label] + cells[0][1]) + ' |']
    return ['| ' + ' | '.join([row.label if i == 0 else '', mode] + got) + ' |'
            for i, (mode, got) in enumerate(cells)]


def colour_lines(row, folder, log=print):
    """Return the lines of a 'colour' table: one per object (symmetric ones starred), mean."""
    runs = []
    for _mode, arguments in row.modes:
        log('evaluate ' + ' '.join(arguments))
        runs.append(run_evaluate(arguments, folder))
    per = [{o['name']: o for o in run['objects']} for run in runs]
    lines = []
    for obj in runs[0]['objects']:
        name = obj['name'] + ('\\*' if obj['symmetric'] else '')
        got = [p[obj['name']] for p in per]
        cells = [name] + [f"{g['accuracy']:.1f}" for g in got]
        cells.append(f"{got[2]['auc_adds']:.1f} / {got[3]['auc_adds']:.1f}")
        lines.append('| ' + ' | '.join(cells) + ' |')
    means = [run['mean'] for run in runs]
    lines.append('| **mean** | ' + ' | '.join(f"{m['accuracy']:.1f}" for m in means) +
                 f" | {means[2]['auc_adds']:.1f} / {means[3]['auc_adds']:.1f} |")
    return lines


def table_lines(name, folder, cheap=False, log=print):
    """Return table ``name``'s lines, its rows run (with ``cheap``, the others as in the file)."""
    table = TABLES[name]
    have = file_lines(name) if cheap else None
    if have is not None and len(have) < len(table.header):
        raise ValueError(f'table {name} is empty in {table.file}: run --write first')
    lines, at = list(table.header), len(table.header)
    for row in table.rows:
        count = table.row_lines(row)
        count = len(have) - at if count is None and have is not None else count
        if cheap and not row.cheap:
            lines.extend(have[at:at + count])
        else:
            got = row_lines(table, row, folder, log)
            lines.extend(got)
            count = len(got) if count is None else count
        at += count
    return lines


def _block(text, name):
    """Return the (start, end) character span of table ``name``'s lines in ``text``."""
    match = re.search(rf'<!-- numbers:begin {re.escape(name)} -->\n(.*?)<!-- numbers:end -->',
                      text, re.S)
    if match is None:
        raise ValueError(f'no <!-- numbers:begin {name} --> ... <!-- numbers:end --> block')
    return match.span(1)


def file_lines(name):
    """Return the lines of table ``name`` as the file has them now."""
    text = (ROOT / TABLES[name].file).read_text()
    start, end = _block(text, name)
    return text[start:end].splitlines()


def write_lines(name, lines):
    """Replace table ``name``'s lines in its file."""
    path = ROOT / TABLES[name].file
    text = path.read_text()
    start, end = _block(text, name)
    path.write_text(text[:start] + '\n'.join(lines) + '\n' + text[end:])


def differences(name, got):
    """Return a list of 'file: expected ... got ...' lines where the file differs."""
    have = file_lines(name)
    if have == got:
        return []
    out = [f'{TABLES[name].file} table {name}:']
    for i in range(max(len(have), len(got))):
        a = have[i] if i < len(have) else '(missing)'
        b = got[i] if i < len(got) else '(missing)'
        if a != b:
            out.append(f'  file:    {a}\n  command: {b}')
    return out


def parse_args(argv=None):
    """Parse the command line."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument('--write', action='store_true', help='rewrite the tables')
    mode.add_argument('--check', action='store_true', help='exit 1 where a table differs')
    mode.add_argument('--list', action='store_true', help='print the tables and commands')
    p.add_argument('--only', nargs='+', choices=sorted(TABLES), help='these tables only')
    p.add_argument('--cheap', action='store_true', help='the tables the test suite checks')
    return p.parse_args(argv)


def main(argv=None):
    """Write, check or list the generated tables; return the exit status."""
    args = parse_args(argv)
    names = list(args.only or TABLES)
    if args.list:
        for name in names:
            for row in TABLES[name].rows:
                for mode, arguments in row.modes:
                    print(f'{name}: {row.label} [{mode}]: python -m cloudaae_ros evaluate '
                          + ' '.join(arguments))
        return 0
    problems = []
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            got = table_lines(name, folder, args.cheap, log=lambda s: print(s, file=sys.stderr))
            if args.write:
                write_lines(name, got)
            else:
                problems += differences(name, got)
    print('\n'.join(problems) if problems else f'{len(names)} tables as their commands print')
    return 1 if problems else 0


if __name__ == '__main__':
    sys.exit(main())

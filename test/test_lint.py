# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Lint: flake8 (ament_flake8, 99 columns), pep257 docstrings, copyright headers.

Docstrings are Google style (``Args:``/``Returns:`` sections, summary on the first line),
so pep257 runs with pydocstyle's ``google`` convention; ament's own default set enforces
the numpy-style section underlines and second-line summaries instead.
"""

import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
FLAKE8_PATHS = ('cloudaae_ros', 'test', 'benchmarks', 'scripts', 'setup.py')
SKIP_DIRS = {'.venv', 'build', 'install', 'log', '__pycache__'}
COPYRIGHT = re.compile(r'# Copyright (\d{4}) cloudaae_ros contributors$')
LICENSE = '# Licensed under the Apache License, Version 2.0'


@pytest.mark.linter
def test_flake8():
    # In a process of its own: flake8 forks its checkers, and a fork of this process (which
    # earlier tests left with DDS threads holding locks) can hang forever.
    paths = [p for p in FLAKE8_PATHS if (REPO / p).exists()]
    proc = subprocess.run([sys.executable, '-m', 'ament_flake8.main', '--linelength', '99',
                           *paths], cwd=REPO, capture_output=True, text=True, timeout=600)
    errors = [line for line in proc.stdout.splitlines() if re.match(r'^\S+\.py:\d+:', line)]
    assert proc.returncode == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(
        errors or [proc.stdout[-2000:], proc.stderr[-2000:]])


@pytest.mark.linter
def test_pep257(monkeypatch, capsys):
    from ament_pep257.main import main
    monkeypatch.chdir(REPO)
    rc = main(argv=['--convention', 'google', 'cloudaae_ros'])
    out = capsys.readouterr()
    problems = [line for line in (out.out + out.err).splitlines() if ': D' in line]
    assert rc == 0, 'pep257 errors:\n' + '\n'.join(problems)


def _python_files():
    for root, dirs, files in os.walk(REPO):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS and not d.startswith('.'))
        for name in sorted(files):
            if name.endswith('.py'):
                yield Path(root) / name


def test_copyright_headers():
    bad = []
    files = list(_python_files())
    assert any(p.name == 'setup.py' for p in files)
    for path in files:
        lines = path.read_text(encoding='utf-8', errors='replace').splitlines()
        if lines and lines[0].startswith('#!'):
            lines = lines[1:]
        head = lines[:2] + ['', '']
        if not (COPYRIGHT.match(head[0]) and head[1] == LICENSE):
            bad.append(str(path.relative_to(REPO)))
    assert not bad, 'missing copyright/license header:\n' + '\n'.join(bad)

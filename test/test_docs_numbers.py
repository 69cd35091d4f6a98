# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The README's and docs' generated tables are what their commands print today."""

import subprocess
import sys

import pytest


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_shipped_sets_rows_match_their_commands(repo_root):
    """scripts/docs_numbers.py --check --cheap: the rows of the sets the repository ships."""
    run = subprocess.run([sys.executable, 'scripts/docs_numbers.py', '--check', '--cheap'],
                         cwd=repo_root, capture_output=True, text=True, timeout=850)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    assert 'tables as their commands print' in run.stdout


def test_every_generated_table_is_in_its_file(repo_root):
    sys.path.insert(0, str(repo_root / 'scripts'))
    try:
        import docs_numbers
    finally:
        sys.path.pop(0)
    for name, table in docs_numbers.TABLES.items():
        lines = docs_numbers.file_lines(name)
        assert lines[:2] == list(table.header), name
        if table.kind == 'colour':  # a line per object of the set, then the mean
            assert len(lines) > 3 and lines[-1].startswith('| **mean** |'), name
            assert all(line.count('|') == lines[0].count('|') for line in lines), name
            continue
        assert len(lines) == 2 + sum(table.row_lines(r) for r in table.rows), name
        for row in table.rows:
            assert any(row.label in line for line in lines), (name, row.label)

# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The README's library example runs as written (imports, shapes, the bundled model)."""

import re


def test_readme_library_example_runs(capsys, repo_root):
    text = (repo_root / 'README.md').read_text()
    section = text[text.index('## Library example'):]
    code = re.search(r'```python\n(.*?)```', section, re.S).group(1)
    exec(compile(code, 'README.md', 'exec'), {'__name__': 'readme_example'})  # noqa: S102
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5, lines  # one line per object of the first demo frame
    assert all(re.match(r'\w+ +score (0|1)\.\d\d t \[', line) for line in lines), lines

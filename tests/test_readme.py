"""The README's Python API snippet runs as written."""
import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_python_api_snippet_runs_as_written(tmp_path, monkeypatch):
    section = README.read_text().split("## Python API", 1)[1]
    [snippet] = re.findall(r"```python\n(.*?)```", section.split("\n## ", 1)[0], re.S)
    monkeypatch.chdir(tmp_path)  # it writes runs/lr_search here
    namespace = {}
    exec(compile(snippet, "README.md", "exec"), namespace)
    assert (tmp_path / "runs" / "lr_search" / "summary.csv").is_file()
    assert namespace["policy"].config.lr in (1e-4, 3e-4, 1e-3)
    action = np.asarray(namespace["action"])
    assert action.shape == () and 0 <= int(action) < namespace["policy"].obs_size

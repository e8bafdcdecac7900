"""The house rules: the dependency rule and no import cycles (import-linter, contracts in
pyproject.toml), pymavlink only in the link layer, BLAS pinned under the tests."""

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("autopilot", "sim", "logs")


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at any depth of its code (also inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
    return out


def test_the_dependency_rule_and_no_cycles_hold():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    r = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "2 kept, 0 broken" in r.stdout


def test_only_the_link_layer_imports_pymavlink():
    offenders = [
        str(p.relative_to(ROOT))
        for pkg in PACKAGES + ("scripts",)
        for p in (ROOT / pkg).rglob("*.py")
        if "autopilot/link" not in p.as_posix() and any(m.split(".")[0] == "pymavlink" for m in _imports(p))
    ]
    assert offenders == []


@pytest.mark.parametrize("module", ["autopilot.vocabulary", "autopilot.geometry"])
def test_the_bottom_layer_imports_nothing_of_the_project(module):
    path = ROOT / (module.replace(".", "/") + ".py")
    assert not {m for m in _imports(path) if m.split(".")[0] in PACKAGES}


def test_blas_is_pinned_to_one_thread_under_the_tests():
    import numpy  # noqa: F401  (the BLAS library is loaded with numpy)
    from threadpoolctl import threadpool_info

    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    assert blas and all(i["num_threads"] == 1 for i in blas)

"""The install's shape: a core a lab can put its own device on the wire with (zenoh, numpy,
msgpack), extras for the rest (pyproject.toml), and a clear error when an extra is missing.

The core is checked without building a venv: a child process whose importer refuses every extra's
modules imports the core's modules and runs their commands' start-up."""

import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

from ddteleop.cli import EXTRA_OF_MODULE

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
CORE_MODULES = ("services.common.wire", "services.common.wire_schema", "services.common.zenoh_bus",
                "services.master.node", "services.assist.node", "services.operator.node", "ddteleop.trial",
                "ddteleop.launch", "ddteleop.cli")


def _name(requirement: str) -> str:
    for sep in "<>=!~[; ":
        requirement = requirement.split(sep)[0]
    return requirement.lower()


def without_extras(code: str) -> subprocess.CompletedProcess:
    blocked = sorted(EXTRA_OF_MODULE)
    prelude = textwrap.dedent(f"""
        import importlib.abc, sys
        class NoExtras(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name.split(".")[0] in {blocked!r}:
                    raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        sys.meta_path.insert(0, NoExtras())
        """)
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_the_core_dependencies_and_the_extras_are_what_the_modules_need():
    assert sorted(_name(d) for d in PROJECT["dependencies"]) == ["eclipse-zenoh", "msgpack", "numpy"]
    extras = PROJECT["optional-dependencies"]
    for module, (extra, distribution) in EXTRA_OF_MODULE.items():
        assert distribution in {_name(d) for d in extras[extra]}, (module, extra)
    known = {dist for _, dist in EXTRA_OF_MODULE.values()}
    for extra, requirements in extras.items():
        if extra not in ("all", "test"):  # each extra's distribution has its module in the map
            assert {_name(d) for d in requirements} <= known, extra
    assert extras["all"] == [f"ddteleop[{','.join(e for e in extras if e not in ('all', 'test'))}]"]


def test_the_core_imports_and_starts_without_any_extra():
    run = without_extras(f"""
        for module in {CORE_MODULES!r}:
            __import__(module)
        from ddteleop.cli import main
        for command in (["master", "--help"], ["schema", "--json"], ["router", "--help"], ["conduct", "--help"]):
            try:
                main(command)
            except SystemExit as exc:  # --help
                assert exc.code == 0, command
        """)
    assert run.returncode == 0, run.stderr[-3000:]


def test_a_command_whose_extra_is_missing_says_which_to_install():
    run = without_extras("""
        from ddteleop.cli import main
        sys.exit(main(["trial", "--out", "/nonexistent/never-written"]))
        """)
    assert run.returncode == 2, (run.returncode, run.stderr[-3000:])
    assert "extra installs" in run.stderr and "pip install 'ddteleop[" in run.stderr, run.stderr[-3000:]

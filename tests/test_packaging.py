"""The distribution installs one top-level package, ``tcmdp``; ``theory`` and ``deep`` are its subpackages."""

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _imported_modules(folder: Path, skip: str | None = None) -> set[str]:
    """The modules the ``.py`` files under ``folder`` import (absolute imports), leaving out a subfolder ``skip``."""
    names = set()
    for path in folder.rglob("*.py"):
        if skip is not None and skip in path.relative_to(folder).parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module)
    return names


@pytest.mark.parametrize(("folder", "other"), [("theory", "tcmdp.deep"), ("deep", "tcmdp.theory")])
def test_theory_and_deep_never_import_each_other(folder, other):
    bad = sorted(m for m in _imported_modules(REPO / folder) if m == other or m.startswith(other + "."))
    assert bad == [], f"{folder}/ imports {bad}"


def test_core_imports_neither_half():
    core = _imported_modules(REPO / "tcmdp", skip="bridge")
    bad = sorted(m for m in core if m.startswith(("tcmdp.theory", "tcmdp.deep", "tcmdp.bridge")))
    assert bad == [], f"tcmdp/ imports {bad} at module level; subcommands must load lazily"


def test_the_bridge_alone_imports_both_halves_and_neither_half_imports_it():
    bridge = _imported_modules(REPO / "tcmdp" / "bridge")
    assert any(m.startswith("tcmdp.theory") for m in bridge) and any(m.startswith("tcmdp.deep") for m in bridge)
    for folder in ("theory", "deep"):
        bad = sorted(m for m in _imported_modules(REPO / folder) if m.startswith("tcmdp.bridge"))
        assert bad == [], f"{folder}/ imports {bad}: only the bridge may depend on both halves"


def test_no_top_level_theory_or_deep_imports():
    for folder in ("tcmdp", "theory", "deep", "tests", "paper_figures", "benchmarks"):
        bad = {m for m in _imported_modules(REPO / folder) if m.split(".")[0] in ("theory", "deep")}
        assert bad == set(), f"{folder}/ still imports the old top-level names {sorted(bad)}"


def test_installed_subpackages_resolve_to_the_repository_folders():
    code = "import tcmdp.theory, tcmdp.deep; print(tcmdp.theory.__file__); print(tcmdp.deep.__file__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert Path(out[0]).parent.name == "theory" and Path(out[1]).parent.name == "deep"


@pytest.mark.slow
def test_wheel_has_one_top_level_package(tmp_path):
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp_path), str(REPO)],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = tmp_path.glob("tcmdp-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        (top_level,) = [n for n in names if n.endswith(".dist-info/top_level.txt")]
        assert zf.read(top_level).decode().split() == ["tcmdp"]
    roots = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert roots == {"tcmdp"}
    # every package folder of the repository is in the wheel, so a new subpackage cannot be forgotten
    for folder, prefix in (("tcmdp", "tcmdp"), ("theory", "tcmdp/theory"), ("deep", "tcmdp/deep")):
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.relative_to(REPO / folder).as_posix()
            assert f"{prefix}/{rel}" in names, f"{folder}/{rel} is missing from the wheel: add it to pyproject.toml"
    # the package data: the sweep's Slurm launcher and the rates `tcmdp sweep --estimate` reads
    assert {"tcmdp/deep/sweep/slurm.sbatch", "tcmdp/deep/sweep/sweep_rates.json"} <= set(names)


def _project() -> dict:
    import tomllib

    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]


def _requirements(group: str | None = None) -> list[str]:
    """The distributions a group names (``None``: the bare install), extras of tcmdp itself as ``tcmdp[...]``."""
    import re

    project = _project()
    specs = project["dependencies"] if group is None else project["optional-dependencies"][group]
    names = []
    for spec in specs:
        name = re.split(r"[<>=!~; ]", spec, maxsplit=1)[0].lower()
        names.append(name if name.startswith("tcmdp[") else name.split("[")[0])
    return names


# The import name of a distribution, where it is not the distribution's own name.
_IMPORT_NAMES = {"tensorboard": "torch.utils.tensorboard", "stable-baselines3": "stable_baselines3"}
# What the bare install may import besides its own dependencies: the standard library's and packaging tools'.
_STDLIB = set(sys.stdlib_module_names) | {"tomli"}


def _top_level(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


@pytest.mark.parametrize(
    ("group", "folders"), [(None, ("tcmdp", "theory")), ("deep", ("deep", "tcmdp/bridge")), ("sweep", ("deep",))]
)
def test_every_dependency_is_imported_by_the_part_that_needs_it(group, folders):
    used = set().union(*(_imported_modules(REPO / f) for f in folders))
    for dist in _requirements(group):
        if dist.startswith("tcmdp[") or dist == "tomli":
            continue
        name = _IMPORT_NAMES.get(dist, dist)
        assert any(m == name or m.startswith(name + ".") for m in used), (
            f"{dist} ({group}) is imported by none of {folders}"
        )


def test_the_bare_install_imports_only_its_own_dependencies():
    # tcmdp and tcmdp.theory must work with `pip install tcmdp` alone: numpy, scipy, matplotlib, tqdm.
    # The one exception: tcmdp.theory.batched, behind the jax extra (it says so in one line when jax is missing).
    # IPython: tcmdp.notebooks.show_figure displays a figure in the notebook kernel calling it, which has IPython.
    allowed = {_IMPORT_NAMES.get(d, d) for d in _requirements()} | _STDLIB | {"tcmdp", "IPython"}
    # tcmdp.bridge needs the deep extra: it is the part where theory meets the deep agents.
    for folder, skip in (("tcmdp", "bridge"), ("theory", "batched")):
        extra = sorted(_top_level(_imported_modules(REPO / folder, skip=skip)) - allowed)
        assert extra == [], f"{folder}/ imports {extra}, which the bare install does not have"
    batched = _top_level(_imported_modules(REPO / "theory" / "batched")) - allowed
    assert batched == {"jax"}, batched


def test_extras_split_the_heavy_dependencies_from_the_theory():
    bare = set(_requirements())
    assert bare == {"numpy", "scipy", "matplotlib", "tqdm", "tomli"}
    assert {"torch", "gymnasium", "mujoco", "tensorboard"} <= set(_requirements("deep"))
    assert {"tcmdp[deep]", "ray"} <= set(_requirements("sweep"))
    assert {"tcmdp[deep]", "stable-baselines3"} <= set(_requirements("sb3"))
    assert _requirements("all") == ["tcmdp[deep,sweep,sb3,jax]"]
    assert {"pytest", "rliable", "cvxpy"} <= set(_requirements("dev"))
    # The names the runtime checks give users are the extras that exist.
    from tcmdp.extras import EXTRAS

    assert set(EXTRAS) <= set(_project()["optional-dependencies"])
    for extra, modules in EXTRAS.items():  # import names are distribution names with "_" for "-"
        assert {m.replace("_", "-") for m in modules} <= set(_requirements(extra)), (extra, modules)


def test_torch_has_a_lower_bound_and_no_cap():
    import importlib.metadata
    import re

    from packaging.requirements import Requirement
    from packaging.version import Version

    deps = _project()["optional-dependencies"]["deep"]
    torch = Requirement(next(d for d in deps if re.match(r"torch\b", d)))
    assert [s.operator for s in torch.specifier] == [">="], f"torch needs a lower bound only: {torch}"
    installed = Version(importlib.metadata.version("torch"))
    assert torch.specifier.contains(Version(installed.public)), f"installed torch {installed} is outside {torch}"


_BARE_SOLVE = """
import importlib.util, json
from tcmdp import Ball
from tcmdp.theory import TC, river_swim, solve
print(json.dumps({
    "torch": importlib.util.find_spec("torch") is not None,
    "v": solve(TC(river_swim(n_states=4, n_psi=5), Ball(0.3)), tol=1e-10).v.tolist(),
}))
"""


@pytest.mark.slow
def test_the_bare_install_solves_a_tc_model_and_names_the_extra_it_lacks(tmp_path):
    import json

    from tcmdp import Ball
    from tcmdp.theory import TC, river_swim, solve

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py, tcmdp = venv / "bin" / "python", venv / "bin" / "tcmdp"
    install = subprocess.run(
        [str(py), "-m", "pip", "install", "--quiet", str(REPO)], capture_output=True, text=True, timeout=900
    )
    assert install.returncode == 0, install.stderr[-3000:]
    out = subprocess.run([str(py), "-c", _BARE_SOLVE], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    bare = json.loads(out.stdout)
    assert bare["torch"] is False  # nothing of the deep half came along
    here = solve(TC(river_swim(n_states=4, n_psi=5), Ball(0.3)), tol=1e-10).v
    np.testing.assert_allclose(bare["v"], here, atol=2e-10)
    # The deep half and its commands stop at once, in one line naming the extra.
    deep = subprocess.run([str(py), "-c", "import tcmdp.deep"], capture_output=True, text=True, cwd=tmp_path)
    assert deep.returncode == 1
    assert deep.stderr.strip().splitlines()[-1] == (
        "tcmdp.extras.MissingExtraError: tcmdp.deep needs the 'deep' extra (missing: torch, gymnasium, mujoco, "
        "tensorboard); install it with pip install 'tcmdp[deep]'"
    )
    for command in ("train", "evaluate", "report", "sweep"):
        cli = subprocess.run([str(tcmdp), command, "--help"], capture_output=True, text=True, cwd=tmp_path)
        assert cli.returncode == 1 and cli.stdout == "", (command, cli.stdout)
        assert cli.stderr.startswith(f"tcmdp {command}: error: tcmdp.deep needs the 'deep' extra"), cli.stderr
        assert len(cli.stderr.strip().splitlines()) == 1, cli.stderr
    theory = subprocess.run(
        [str(tcmdp), "theory", "solve", "--model", "river_swim", "--radii", "0", "1", "--out", str(tmp_path / "t")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert theory.returncode == 0, theory.stderr[-3000:]

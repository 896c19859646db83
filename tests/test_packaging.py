"""Packaging: pyproject.toml's dependencies are ranges (an upper bound only with its reason beside it),
constraints.txt is the exact tested set that scripts/setup.sh installs through (inside every range, equal
to what is installed here, nothing the extras pull in left out), and the wheel carries every package and
the shipped weights, so a non-editable install in a fresh virtual environment runs ``dthrl eval``."""

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PYPROJECT = os.path.join(ROOT, "pyproject.toml")
CONSTRAINTS = os.path.join(ROOT, "constraints.txt")
SETUP = os.path.join(ROOT, "scripts", "setup.sh")
tomllib = pytest.importorskip("tomllib", reason="tomllib needs Python 3.11")
requirements = pytest.importorskip("packaging.requirements", reason="the packaging library is not installed")
from packaging.utils import canonicalize_name  # noqa: E402  (after the importorskip above)
from packaging.version import Version  # noqa: E402

UPPER_OPERATORS = ("<", "<=", "!=", "==", "===", "~=")  # each needs its reason as a comment


def _project():
    with open(PYPROJECT, "rb") as f:
        return tomllib.load(f)["project"]


def _setup_extras():
    """The extras scripts/setup.sh installs (its ``-e '.[a,b]'``)."""
    (extras,) = re.findall(r"-e '\.\[([^\]]+)\]'", open(SETUP).read())
    return extras.split(",")


def _setup_requirements():
    """pyproject.toml's requirements that scripts/setup.sh installs: the dependencies and its extras."""
    project = _project()
    texts = list(project["dependencies"])
    for extra in _setup_extras():
        texts += project["optional-dependencies"][extra]
    return [requirements.Requirement(t) for t in texts]


def _constraints():
    """constraints.txt as {canonical name: (name as written, Version)}."""
    pins = {}
    for line in open(CONSTRAINTS).read().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        assert sep and re.fullmatch(r"[A-Za-z0-9._-]+", name) and version, f"not name==version: {line!r}"
        key = canonicalize_name(name)
        assert key not in pins, f"{name} twice in constraints.txt"
        pins[key] = (name, Version(version))
    return pins


def _reason(requirement_text: str) -> str:
    """The comment beside a requirement in pyproject.toml: after it on its line, or the comment lines just above."""
    lines = open(PYPROJECT).read().splitlines()
    quoted = f'"{requirement_text}"'
    (i,) = [i for i, line in enumerate(lines) if quoted in line]
    after = lines[i].split(quoted, 1)[1]
    if "#" in after:
        return after.split("#", 1)[1]
    block = []
    for line in reversed(lines[:i]):
        if not line.strip().startswith("#"):
            break
        block.append(line.strip().lstrip("#"))
    return " ".join(reversed(block))


def test_dependencies_are_ranges_with_reasons_for_upper_bounds():
    project = _project()
    texts = list(project["dependencies"]) + [t for extra in project["optional-dependencies"].values() for t in extra]
    for text in texts:
        req = requirements.Requirement(text)
        operators = {s.operator for s in req.specifier}
        pinned = "==" in operators and _reason(text).strip()  # an exact pin only with its reason
        assert ">=" in operators or pinned, f"{text}: no lower bound (the tested version), or a pin without its reason"
        for spec in req.specifier:
            if spec.operator in UPPER_OPERATORS:
                reason = _reason(text)
                assert reason.strip(), f"{text}: {spec} without its reason as a comment"
                assert spec.version in reason, f"{text}: the comment beside it does not name {spec}: {reason!r}"


def test_constraints_pin_a_version_inside_every_range():
    pins = _constraints()
    assert "dthrl" not in pins, "the project itself is not a constraint"
    for req in _setup_requirements():
        key = canonicalize_name(req.name)
        assert key in pins, f"{req.name} (pyproject.toml) is not pinned in constraints.txt"
        assert req.specifier.contains(pins[key][1], prereleases=True), f"constraints.txt's {pins[key][1]} is outside {req}"


def test_setup_installs_through_the_constraints():
    script = open(SETUP).read()
    assert re.search(r"^CONSTRAINTS=constraints\.txt$", script, re.M)
    (pip,) = re.findall(r"^PIP=\((.*)\)$", script, re.M)
    assert '"$VENV/bin/pip" install' in pip and '-c "$CONSTRAINTS"' in pip
    for line in script.splitlines():
        if re.search(r"\bpip\"?\s+install\b", line) and not line.lstrip().startswith(("#", "PIP=(")):
            pytest.fail(f"a pip install without the constraints: {line.strip()}")
    assert script.count('"${PIP[@]}"') >= 2
    (want,) = re.findall(r"^want=.*$", script, re.M)
    assert "pyproject.toml" in want and '"$CONSTRAINTS"' in want, "the stamp must follow both files"


def _pulled_in(reqs):
    """Canonical names of everything ``reqs`` pull in, through the installed packages' metadata
    (markers evaluated here, with the extras each requirement asks for)."""
    seen, missing, todo = set(), set(), [(canonicalize_name(r.name), frozenset(r.extras)) for r in reqs]
    while todo:
        name, extras = todo.pop()
        if (name, extras) in seen:
            continue
        seen.add((name, extras))
        try:
            requires = metadata.distribution(name).requires or []
        except metadata.PackageNotFoundError:
            missing.add(name)
            continue
        for text in requires:
            req = requirements.Requirement(text)
            environments = [{"extra": e} for e in extras] or [{"extra": ""}]
            if req.marker is None or any(req.marker.evaluate(env) for env in environments):
                todo.append((canonicalize_name(req.name), frozenset(req.extras)))
    return {name for name, _ in seen}, missing


def test_the_constraints_are_the_installed_set():
    pins = _constraints()
    wrong, absent = [], []
    for key, (name, version) in sorted(pins.items()):
        try:
            installed = Version(metadata.version(key))
        except metadata.PackageNotFoundError:
            absent.append(name)
            continue
        if installed != version:
            wrong.append(f"{name}: constraints.txt {version}, installed {installed}")
    assert not wrong, "constraints.txt differs from the installed set:\n" + "\n".join(wrong)
    pulled, missing = _pulled_in(_setup_requirements())
    unpinned = sorted(pulled - missing - set(pins))
    assert not unpinned, f"installed for pyproject.toml / setup.sh's extras but not in constraints.txt: {unpinned}"
    stale = sorted(set(pins) - pulled)
    assert missing or not stale, f"in constraints.txt but nothing pyproject.toml / setup.sh installs needs them: {stale}"
    if absent or missing:
        pytest.skip(f"not installed here (not a `make setup` environment): {sorted(set(absent) | missing)}")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The wheel, built as ``pip wheel --no-build-isolation`` builds it (pyproject.toml's build
    backend, called in a process of its own, with the installed setuptools; offline), without pip's
    own process around it (a second interpreter start, half a second)."""
    with open(PYPROJECT, "rb") as f:
        backend = tomllib.load(f)["build-system"]["build-backend"]
    if importlib.util.find_spec(backend.split(".")[0]) is None:
        pytest.skip(f"the build backend {backend} is not installed in this interpreter")
    tmp = tmp_path_factory.mktemp("wheel")
    # built from a copy: setuptools leaves build/ behind, which would also leak into later wheels;
    # results/ and docs/ are no package (17 MB of records and figures)
    source = tmp / "src"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "runs", "build", "*.egg-info",
                                                                "__pycache__", ".pytest_cache", "results", "docs"))
    subprocess.run([sys.executable, "-c", f"import {backend} as backend; backend.build_wheel({str(tmp)!r})"],
                   cwd=source, check=True, capture_output=True)
    (built,) = tmp.glob("dthrl-*.whl")
    return built


def test_the_wheel_holds_every_package_and_the_shipped_weights(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for shipped in ("mtgc_dt_goal_pel.pt", "approach.pt", "approach_ppo.zip"):
        assert f"policies/checkpoints/{shipped}" in names
    for package in ("policies/core", "policies/primitives", "policies/data", "policies/models", "policies/methods",
                    "policies/evaluation", "policies/experiments", "policies/cli", "maniskill_dthrl/tasks",
                    "robosuite_dthrl/tasks", "demos"):
        assert f"{package}/__init__.py" in names, package
    assert not any(n.startswith(("tests/", "experiments/")) for n in names)  # the results protocol stays in the checkout


def _run(args, cwd, env, timeout=120):
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{' '.join(map(str, args))} failed:\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    return done.stdout


def test_the_wheel_installed_in_a_fresh_venv_runs_dthrl_eval(wheel, tmp_path):
    """The wheel alone (``--no-deps --no-index``) in a new virtual environment that sees this
    interpreter's site-packages for the dependencies only (a ``.pth``; ``--system-site-packages`` would
    give the base interpreter's, not this venv's): ``dthrl eval`` on the symbolic backend with the
    shipped checkpoint, read from the installed package, not this source tree."""
    venv = pytest.importorskip("venv", reason="the venv module is not available")
    if importlib.util.find_spec("pip") is None:
        pytest.skip("pip is not installed in this interpreter")
    target = tmp_path / "venv"
    try:
        venv.EnvBuilder(with_pip=False).create(target)
    except Exception as e:  # e.g. Debian's python3 without python3-venv
        pytest.skip(f"cannot create a virtual environment: {e}")
    python = target / "bin" / "python"
    purelib = _run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path, None).strip()
    parents = [p for p in sys.path if os.path.basename(p) in ("site-packages", "dist-packages") and os.path.isdir(p)]
    # plain paths: the .pth files there (this checkout's editable install) are not run
    with open(os.path.join(purelib, "dependencies.pth"), "w") as f:
        f.write("\n".join(parents) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--quiet", "--no-deps", "--no-index",
          "--disable-pip-version-check", str(wheel)], tmp_path, env)
    dthrl = target / "bin" / "dthrl"  # the console script, run by the venv's interpreter
    assert dthrl.read_text().splitlines()[0] == f"#!{python}"
    both = ["eval", "--backend", "symbolic", "--task", "both", "--episodes", "1", "--seeds", "1", "--no-progress", "--json"]
    objects = ["eval", "--checkpoint", "objects", "--backend", "symbolic", "--task", "stack", "--num-cubes", "6",
               "--episodes", "1", "--seeds", "1", "--no-progress", "--json"]
    # in one process (each loads torch, seconds each): where the package and its default checkpoint load
    # from; `dthrl eval` through the console script with the shipped checkpoint; then the shipped
    # object-centric model by name, from the wheel's package data (3 to 6 cubes: test_command_failures)
    out = _run([python, "-c", "import json, runpy, sys, policies; from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT; "
                "print(json.dumps([policies.__file__, SHIPPED_CHECKPOINT])); "
                f"sys.argv = [{str(dthrl)!r}, *{both!r}]\n"
                f"try: runpy.run_path({str(dthrl)!r}, run_name='__main__')\n"
                "except SystemExit as done: assert done.code in (0, None), done.code\n"
                f"from policies.cli import main; raise SystemExit(main({objects!r}))"], tmp_path, env)
    for path in json.loads(out.splitlines()[0]):
        assert os.path.realpath(path).startswith(os.path.realpath(purelib)), f"{path} is not the installed wheel's"
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert [r["task"] for r in rows[:2]] == ["stack", "sort"] and len(rows) == 3
    assert all(r["episodes"] == 1 and 0.0 <= r["success_rate_mean"] <= 1.0 for r in rows[:2])
    assert rows[2]["episodes"] == 1 and rows[2]["task"] == "stack"


def test_the_shipped_weights_are_found_as_package_resources():
    from policies.checkpoints import shipped
    from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT
    from policies.primitives.approach import SHIPPED_APPROACH

    folder = os.path.join(ROOT, "policies", "checkpoints")
    assert SHIPPED_CHECKPOINT == shipped("mtgc_dt_goal_pel.pt") and os.path.isfile(SHIPPED_CHECKPOINT)
    assert os.path.dirname(SHIPPED_CHECKPOINT) == folder and os.path.isfile(SHIPPED_APPROACH)
    from policies.checkpoints import SHIPPED_POLICIES, policy_checkpoint

    for name, (file, _) in SHIPPED_POLICIES.items():  # every shipped policy is in the package
        assert policy_checkpoint(name) == os.path.join(folder, file) and os.path.isfile(os.path.join(folder, file))

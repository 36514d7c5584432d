"""The wheel works outside the checkout (issue 16): built from a copy of the sources, installed into
fresh virtual environments under tmp, every command run from a directory outside the checkout,
with the ``[rig]`` extra and without it (the controller side alone, no MuJoCo).

Installing the dependencies from an index would take minutes, so each fresh venv gets the wheel
alone (``--no-deps``) and sees this interpreter's site-packages through a ``.pth`` file: the
third-party packages come from there, ``stewart_hil`` and ``drives`` only from the wheel (a
``.pth`` line adds a directory without running the ``.pth`` files inside it, so this venv's
editable-install finder never loads; the first test checks that). "Without [rig]" blocks the
import of ``mujoco`` in that venv, as if it were not installed.
"""

from __future__ import annotations

import importlib.util
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from stewart_hil.transport import free_ports

ROOT = Path(__file__).resolve().parents[1]
OUTER_EXE = Path(sys.executable).with_name("stewart-hil")
#: what the wheel is built from (pyproject.toml names README.md as the long description)
SOURCES = ("pyproject.toml", "README.md", "stewart_hil", "drives", "config")
HAVE_MUJOCO = importlib.util.find_spec("mujoco") is not None
needs_mujoco = pytest.mark.skipif(not HAVE_MUJOCO, reason="the [rig] extra is not installed here")

# In the venv "without [rig]": `import mujoco` fails as it does when mujoco is not installed.
NO_MUJOCO = '''\
import sys


class _NoMujoco:
    def find_spec(self, name, path=None, target=None):
        if name == "mujoco" or name.startswith("mujoco."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, _NoMujoco())
'''

PROBE = '''\
import json, sys
import drives, stewart_hil
from stewart_hil.config import config_dir
print(json.dumps({"stewart_hil": stewart_hil.__file__, "drives": drives.__file__,
                  "config_dir": str(config_dir()), "path": sys.path,
                  "finders": [type(f).__module__ for f in sys.meta_path]}))
'''


def _env(**extra: str) -> dict[str, str]:
    """This environment without any PYTHON* or STEWART_HIL_* variable (no PYTHONPATH into the
    checkout, no configuration override)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "STEWART_HIL_"))}
    env.update(MPLBACKEND="Agg", PYTHONNOUSERSITE="1", PYTHONDONTWRITEBYTECODE="1", **extra)
    return env


def _run(cmd: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=_env(), capture_output=True,
                          text=True, timeout=timeout)


def _ok(r: subprocess.CompletedProcess) -> str:
    return f"exit {r.returncode}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built with this venv's setuptools from a copy of the sources (nothing is
    written into the checkout; no stale build/ of the checkout can slip into it)."""
    src = tmp_path_factory.mktemp("src")
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=ignore)
        else:
            shutil.copy2(ROOT / name, src / name)
    dist = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps",
                        "--no-build-isolation", "--no-index", "-q", "-w", str(dist)],
                       capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 0, ("pip wheel failed (it needs setuptools>=68 and wheel in this "
                               "venv: the [test] extra)\n" + _ok(r))
    wheels = sorted(dist.glob("stewart_hil-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def _venv(root: Path, wheel: Path, *, mujoco: bool) -> Path:
    """A fresh venv at ``root`` holding the wheel only; returns its site-packages."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True,
                   timeout=120, env=_env())
    py = root / "bin" / "python"
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps",
                        "--no-index", "-q", str(wheel)],
                       capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 0, _ok(r)
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; "
                                "print(sysconfig.get_paths()['purelib'])"], check=True,
                               capture_output=True, text=True, env=_env()).stdout.strip())
    deps = [p for p in dict.fromkeys(sys.path)
            if p and Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()]
    assert deps, sys.path
    (site / "_stewart_hil_test_deps.pth").write_text("\n".join(deps) + "\n")
    if not mujoco:
        (site / "_stewart_hil_test_no_mujoco.py").write_text(NO_MUJOCO)
        (site / "_stewart_hil_test_no_mujoco.pth").write_text(
            "import _stewart_hil_test_no_mujoco\n")
    return site


@pytest.fixture(scope="module")
def rig_venv(wheel, tmp_path_factory) -> tuple[Path, Path]:
    """(bin, site-packages) of `pip install stewart_hil-*.whl[rig]`."""
    root = tmp_path_factory.mktemp("venv-rig")
    return root / "bin", _venv(root, wheel, mujoco=True)


@pytest.fixture(scope="module")
def bare_venv(wheel, tmp_path_factory) -> tuple[Path, Path]:
    """(bin, site-packages) of `pip install stewart_hil-*.whl`: no MuJoCo."""
    root = tmp_path_factory.mktemp("venv-bare")
    return root / "bin", _venv(root, wheel, mujoco=False)


def _imports_from(bin_: Path, site: Path, cwd: Path) -> dict:
    """Where the venv imports stewart-hil from: the wheel in its site-packages, not the checkout."""
    r = _run([bin_ / "python", "-c", PROBE], cwd)
    assert r.returncode == 0, _ok(r)
    got = json.loads(r.stdout)
    for key in ("stewart_hil", "drives", "config_dir"):
        assert Path(got[key]).is_relative_to(site), (key, got[key], site)
    assert Path(got["config_dir"]) == site / "stewart_hil" / "_config"
    assert str(ROOT) not in got["path"], got["path"]
    assert not any("__editable__" in m for m in got["finders"]), got["finders"]
    return got


# ------------------------------------------------------------------------------------------------


def test_the_wheel_holds_every_package_and_every_configuration_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = sorted(p.relative_to(ROOT).as_posix()
                      for top in ("stewart_hil", "drives") for p in (ROOT / top).rglob("__init__.py"))
    assert packages and len(packages) > 10
    missing = [p for p in packages if p not in names]
    assert not missing, f"packages not in the wheel (list them in pyproject.toml): {missing}"
    config = sorted(p.relative_to(ROOT / "config").as_posix()
                    for p in (ROOT / "config").rglob("*") if p.is_file())
    for sub in ("can.yaml", "eds/stewart_hil_emulator.eds", "trajectories/roll.yaml",
                "hardware/akd.yaml", "identified/virtual-rig.yaml"):
        assert sub in config, sub
    missing = [c for c in config if f"stewart_hil/_config/{c}" not in names]
    assert not missing, f"config/ files not in the wheel (pyproject.toml package-data): {missing}"
    assert not [n for n in names if n.startswith(("config/", "tests/", "tools/"))]
    meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = zipfile.ZipFile(wheel).read(meta).decode()
    assert "Provides-Extra: rig" in text
    assert any(line.startswith("Requires-Dist: mujoco") and 'extra == "rig"' in line
               for line in text.splitlines()), text


def test_an_editable_install_reads_the_checkouts_config():
    import stewart_hil
    from stewart_hil.config import config_dir

    if not Path(stewart_hil.__file__).is_relative_to(ROOT):
        pytest.skip("stewart_hil is not imported from this checkout")
    assert config_dir() == ROOT / "config"


@needs_mujoco
def test_with_rig_model_check_and_sim_run_outside_the_checkout(rig_venv, tmp_path):
    bin_, site = rig_venv
    _imports_from(bin_, site, tmp_path)
    r = _run([bin_ / "stewart-hil", "model-check"], tmp_path)
    assert r.returncode == 0, _ok(r)
    assert f"configuration    {site / 'stewart_hil' / '_config'}\n" in r.stdout
    assert "home height      0.7672 m" in r.stdout
    assert "plant speed" in r.stdout and "x real time" in r.stdout, r.stdout
    r = _run([bin_ / "stewart-hil", "sim", "--cycles", "300", "--no-live"], tmp_path)
    assert r.returncode == 0, _ok(r)
    runs = list((tmp_path / "runs").glob("*/run.json"))      # run.out_dir is relative to cwd
    assert len(runs) == 1, list(tmp_path.rglob("*"))
    s = json.loads(runs[0].read_text())
    assert s["stop_reason"] == "cycle limit (300 cycles)" and s["fault"] is False, s["stop_reason"]
    assert s["trajectory"] == "roll" and s["safety"]["drives_disabled"] is True
    assert (runs[0].parent / "run.csv").is_file()


def test_without_rig_the_controller_side_runs_and_the_rig_commands_say_why_not(bare_venv,
                                                                                tmp_path):
    bin_, site = bare_venv
    _imports_from(bin_, site, tmp_path)
    exe = bin_ / "stewart-hil"
    r = _run([bin_ / "python", "-c", "import mujoco"], tmp_path)
    assert r.returncode == 1 and "No module named 'mujoco'" in r.stderr, _ok(r)

    r = _run([exe, "model-check"], tmp_path)
    assert r.returncode == 0, _ok(r)
    assert ("plant            not available (No module named 'mujoco'); install "
            "stewart-hil[rig]") in r.stdout

    # drives scan on the virtual bus with nobody there: an empty scan, exit 1, no traceback
    r = _run([exe, "drives", "scan", "--listen", "0.2", "--probe-timeout", "0.2"], tmp_path)
    assert r.returncode == 1, _ok(r)
    assert "0 node(s) found (6 pinged)" in r.stdout and "Traceback" not in r.stderr, _ok(r)

    # run --dry-run with no drives: past imports and configuration, one line naming the timeout
    r = _run([exe, "run", "--dry-run", "--no-live", "--cycles", "10",
              "--set", "can.boot_timeout_s=0.5"], tmp_path)
    assert r.returncode == 2, _ok(r)
    assert r.stderr.strip() == ("stewart-hil run: node 1: no boot-up, heartbeat or SDO answer "
                                "(device type 0x1000) within can.boot_timeout_s 0.5 s"), _ok(r)

    # the commands that need the virtual rig: one line saying how to get it, exit 2
    for cmd in (["sim", "--cycles", "10", "--no-live"], ["rig"], ["compare", "--motions", "roll"],
                ["identify-friction"]):
        r = _run([exe, *cmd], tmp_path)
        assert r.returncode == 2, (cmd, _ok(r))
        assert r.stderr.count("\n") == 1 and r.stderr.startswith(f"stewart-hil {cmd[0]}: "), \
            (cmd, _ok(r))
        assert "needs mujoco" in r.stderr and "pip install 'stewart-hil[rig]'" in r.stderr, \
            (cmd, _ok(r))
    assert not list(tmp_path.rglob("run.json")), "nothing ran"


def _read_line(proc: subprocess.Popen, timeout: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    return proc.stdout.readline() if ready else ""


@needs_mujoco
@pytest.mark.skipif(not OUTER_EXE.exists(), reason="stewart-hil not installed in this venv")
def test_without_rig_a_dry_run_against_a_rig_process(bare_venv, tmp_path):
    """The controller side alone (no MuJoCo in its venv) runs `run --dry-run` against drives:
    the virtual rig as a second process (from this venv) over udp_loopback."""
    bin_, _ = bare_venv
    a, b = free_ports()
    # a stall of the shared machine must not fault the heartbeat consumer or lockstep watchdog
    noisy = ["--set", "drive.heartbeat_consumer_ms=5000", "--set", "drive.lockstep_timeout_s=30"]
    rig = subprocess.Popen([str(OUTER_EXE), "rig", "--interface", "udp_loopback",
                            "--channel", f"127.0.0.1:{b}>127.0.0.1:{a}", "--lockstep", *noisy],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           env=_env(PYTHONUNBUFFERED="1"), cwd=tmp_path)
    try:
        first = _read_line(rig, 60)
        assert "stewart-hil rig: 6 drive(s)" in first, first
        out = tmp_path / "dry"
        r = _run([bin_ / "stewart-hil", "run", "--dry-run", "--lockstep", "--no-live",
                  "--interface", "udp_loopback", "--channel", f"127.0.0.1:{a}>127.0.0.1:{b}",
                  "--cycles", "40", "--out", out, *noisy], tmp_path, timeout=180)
        assert r.returncode == 0, _ok(r)
        assert "drives           left disabled: dry run" in r.stdout, r.stdout
        s = json.loads((out / "run.json").read_text())
        assert s["dry_run"] is True and s["fault"] is False, s
        assert s["stop_reason"] == "cycle limit (40 cycles)", s["stop_reason"]
        assert s["safety"]["drives_disabled"] is True, s["safety"]["final_drive_states"]
        rig.send_signal(signal.SIGTERM)
        assert rig.wait(30) == 0
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait(10)
        rig.stdout.close()

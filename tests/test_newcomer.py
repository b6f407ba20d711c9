"""What a newcomer meets first: the README's quick start is what CI runs, the console stays readable, and the
shipped checkpoints evaluate."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
from readme_commands import quick_start_commands  # noqa: E402


def test_ci_runs_the_readme_quick_start_commands_test_command_first(tmp_path):
    commands = quick_start_commands((ROOT / "README.md").read_text())
    assert len(commands) == 3 and "mindmap.sweep ablations --preset smoke" in commands[0]
    assert "pytest" in commands[1] and "mindmap.pretrained" in commands[2]
    # .ci/run with each command replaced by an echo: the order it runs them in, and that a failure fails it
    ci = (ROOT / ".ci" / "run").read_text()
    assert "tools/readme_commands.py README.md" in ci
    fake = tmp_path / "repo"
    (fake / ".ci").mkdir(parents=True)
    (fake / "tools").mkdir()
    (fake / ".ci" / "run").write_text(ci)
    (fake / "tools" / "readme_commands.py").write_text((ROOT / "tools" / "readme_commands.py").read_text())
    readme = "# x\n<!-- quick start: -->\n```bash\necho first\necho pytest second\n# a comment\necho third\n```\n"
    (fake / "README.md").write_text(readme)
    result = subprocess.run(["bash", str(fake / ".ci" / "run")], capture_output=True, text=True)
    assert result.returncode == 0 and result.stdout.split() == ["pytest", "second", "first", "third"]
    (fake / "README.md").write_text(readme.replace("echo first", "false"))
    assert subprocess.run(["bash", str(fake / ".ci" / "run")], capture_output=True).returncode != 0
    assert quick_start_commands("```bash\necho no marker\n```\n") == []


def _idle_episode(*flags, env=None):
    cmd = [sys.executable, "-m", "mindmap.evaluate", "--actor", "idle", "--task", "mug_in_drawer", "--preset",
           "smoke", "--episodes", "1", "--set", "eval.max_steps=3", *flags]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=dict(os.environ, **(env or {})))


def test_the_console_holds_back_robosuite_notices_and_honours_quiet_and_tqdm_disable():
    default = _idle_episode()
    assert default.returncode == 0, default.stderr
    assert "mug_in_drawer idle: 0/1 successes" in default.stdout  # results on stdout
    for noise in ("[robosuite", "gymnasium", "mink"):
        assert noise not in default.stderr and noise not in default.stdout, default.stderr
    assert "eval mug_in_drawer idle" in default.stderr  # the progress bar stays, on stderr
    assert "eval mug_in_drawer" not in _idle_episode(env={"TQDM_DISABLE": "1"}).stderr
    quiet = _idle_episode("-q")
    assert quiet.returncode == 0 and quiet.stderr == "" and "0/1 successes" in quiet.stdout
    assert "[robosuite" in _idle_episode("-v").stderr


@pytest.mark.slow
def test_the_shipped_checkpoints_evaluate_a_short_episode_side_by_side(tmp_path):
    from mindmap.pretrained import main
    result = subprocess.run([sys.executable, "-m", "mindmap.pretrained", "--episodes", "1", "--max-steps", "30",
                             "--jobs", "1", "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "policy" in result.stdout and "mindmap " in result.stdout and "diffuser_actor " in result.stdout
    for noise in ("[robosuite", "gymnasium", "mink"):  # rendering imports more of robosuite: still quiet
        assert noise not in result.stderr, result.stderr
    for variant in ("mindmap", "diffuser_actor"):
        lines = (tmp_path / variant / "episodes.csv").read_text().splitlines()
        assert lines[0].startswith("seed,success") and lines[1].startswith("1000000,")
    assert (tmp_path / "mindmap_rollout.png").stat().st_size > 1000
    assert main(["--episodes", "0"]) == 2


def test_console_scripts_are_installed_and_match_python_m():
    from importlib.metadata import entry_points
    scripts = {e.name: e for e in entry_points(group="console_scripts") if e.name.startswith("mindmap-")}
    assert {"mindmap-sweep", "mindmap-train", "mindmap-evaluate", "mindmap-pretrained"} <= set(scripts)
    for name, entry in scripts.items():
        module = __import__(entry.module, fromlist=["main"])
        assert entry.load() is module.main and entry.module == f"mindmap.{name.removeprefix('mindmap-')}"
    result = subprocess.run([str(Path(sys.executable).parent / "mindmap-sweep"), "ablations", "--dry-run", "-q"],
                            capture_output=True, text=True)
    assert result.returncode == 0 and result.stdout.strip().endswith("24 runs (ablations, preset cpu)")

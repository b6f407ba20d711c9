"""The published tables follow from their evidence (python -m mindmap.results verify), and the check can fail."""
import json
import re
import shutil
from pathlib import Path

import pytest

from mindmap.report.paper import SUPERSEDED, comparison_for
from mindmap.report.verify import verify
from mindmap.results import main

ROOT = Path(__file__).resolve().parent.parent
PUBLISHED = [ROOT / "results" / "paper", ROOT / "results" / "ablations"]


def test_the_committed_tables_follow_from_their_episodes():
    assert verify(PUBLISHED) == []  # every row with its episodes, since 2026-12-21
    assert verify([ROOT / "results" / f"{directory.name}-cpu_long" for directory in PUBLISHED]) == []


@pytest.fixture
def copy(tmp_path):
    """results/paper, results/ablations, the superseded rows the comparison shows and paper_comparison.md, copied to
    edit: as committed, they verify (under a folder named results/, which the comparison names its sources by)."""
    root = tmp_path / "results"
    for directory in PUBLISHED:
        shutil.copytree(directory, root / directory.name, ignore=shutil.ignore_patterns("*.png"))
    for sweep in SUPERSEDED:
        (root / sweep).mkdir()
        shutil.copy(ROOT / "results" / sweep / "runs.csv", root / sweep)
    shutil.copy(ROOT / "results" / "paper_comparison.md", root)
    assert verify([root / directory.name for directory in PUBLISHED]) == []
    return root


def test_a_table_edited_by_hand_fails(copy):
    table = copy / "paper" / "table.md"
    table.write_text(table.read_text().replace("61 % ± 17", "71 % ± 17"))
    problems = verify([copy / "paper", copy / "ablations"])
    assert any("paper/table.md: differs" in p for p in problems)
    comparison = copy / "paper_comparison.md"
    comparison.write_text(comparison.read_text().replace("| 47 % |", "| 48 % |", 1))
    assert any("paper_comparison.md: differs" in p for p in verify([copy / "paper", copy / "ablations"]))
    assert main(["verify", str(copy / "paper")]) == 1


def test_a_row_that_disagrees_with_its_episodes_or_the_protocol_fails(copy):
    episodes = next((copy / "paper" / "episodes").glob("cube_stacking-mindmap-s1-*/episodes.csv"))
    episodes.write_text(episodes.read_text().replace(",False,", ",True,", 1))  # one more success than the row
    assert any("cube_stacking-mindmap-s1" in p and "its episodes" in p for p in verify([copy / "paper"]))
    episodes = next((copy / "ablations" / "episodes").glob("cube_stacking-no_vfm-s2-*/episodes.csv"))
    episodes.write_text("\n".join(episodes.read_text().splitlines()[:-1]) + "\n")  # an episode lost
    assert any("cube_stacking-no_vfm-s2" in p for p in verify([copy / "ablations"]))
    config = next((copy / "ablations" / "episodes").glob("cube_stacking-recon_only-s0-*/config.json"))
    config.write_text(config.read_text().replace('"lr": 0.0003', '"lr": 0.0004'))  # not the protocol's run
    assert any("cube_stacking-recon_only-s0" in p and "hashes to" in p for p in verify([copy / "ablations"]))


def test_verify_names_a_directory_without_runs(tmp_path):
    assert main(["verify", str(tmp_path)]) == 2


def test_where_a_run_computed_is_not_a_config_difference(copy):
    """runtime is in no stage hash: a seed evaluated on a GPU with workers belongs to its cell as much as a CPU one."""
    config = next((copy / "ablations" / "episodes").glob("mug_in_drawer-recon_only-s1-*/config.json"))
    text = config.read_text()
    assert '"runtime"' not in text or '"device": "auto"' in text  # made before the section existed, or with auto
    data = json.loads(text)
    data["runtime"] = {"device": "cuda", "precision": "bf16", "nproc_per_node": 4, "eval_workers": 8}
    config.write_text(json.dumps(data))
    assert verify([copy / "paper", copy / "ablations"]) == []
    data["eval"]["max_steps"] += 1  # anything else is another experiment
    config.write_text(json.dumps(data))
    assert any("mug_in_drawer-recon_only-s1" in p for p in verify([copy / "ablations"]))


def test_a_directory_named_for_a_preset_is_held_to_that_preset(copy):
    """results/paper-cpu_long holds cpu_long's protocol: cube_stacking's cpu rows are its own (the same 48,000
    iterations), a mug row trained cpu's 12,000 iterations is not, and its table is in the paper sweep's order."""
    longer = copy / "paper-cpu_long"
    shutil.copytree(copy / "paper", longer)
    problems = verify([longer])
    assert not any("cube_stacking" in p for p in problems)
    assert any("mug_in_drawer-mindmap-s0" in p and "the protocol builds" in p for p in problems)
    assert main([str(longer / "runs.csv")]) == 0  # rewrites table.md, titled by its directory
    assert not any("table.md" in p for p in verify([longer]))
    header = next(line for line in (longer / "table.md").read_text().splitlines() if line.startswith("| variant"))
    assert header in (copy / "paper" / "table.md").read_text()  # the paper sweep's column order


def test_a_preset_comparison_shows_the_cpu_means_and_verifies(copy):
    """paper_comparison-cpu_long.md: each of cpu_long's cells followed by the cpu preset's mean (cube_stacking's
    the same runs, so the same mean; a cell cpu_long lacks shows only cpu's), checked by verify like the cpu one."""
    for sweep in ("paper", "ablations"):
        longer = copy / f"{sweep}-cpu_long"
        longer.mkdir()
        lines = (copy / sweep / "runs.csv").read_text().splitlines()
        cube = [row for row in lines if row.startswith("cube_stacking,")]
        (longer / "runs.csv").write_text("\n".join([lines[0], *cube]) + "\n")
        for run in (copy / sweep / "episodes").glob("cube_stacking-*"):
            shutil.copytree(run, longer / "episodes" / run.name)
        assert main([str(longer / "runs.csv")]) == 0
    text = comparison_for(copy, "cpu_long")
    assert re.search(r"\| (\d+) % ± [^|]*; cpu \1 % \|", text) and re.search(r"\| –; cpu \d+ % \|", text)
    assert "paper-success1" not in text  # superseded rows are the cpu preset's
    path = copy / "paper_comparison-cpu_long.md"
    path.write_text(text)
    directories = [copy / "paper-cpu_long", copy / "ablations-cpu_long"]
    assert verify(directories) == []
    path.write_text(text.replace("; cpu ", "; cpu 1", 1))
    assert any("paper_comparison-cpu_long.md: differs" in p for p in verify(directories))

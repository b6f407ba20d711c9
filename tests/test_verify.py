"""The published tables follow from their evidence (python -m mindmap.results verify), and the check can fail."""
import shutil
from pathlib import Path

import pytest

from mindmap.report.verify import verify
from mindmap.results import main

ROOT = Path(__file__).resolve().parent.parent
PUBLISHED = [ROOT / "results" / "paper", ROOT / "results" / "ablations"]
# Runs published before per-episode records were archived, to be re-evaluated from their exact configs: the only
# problems allowed in the committed results (remove a name once its episodes are published).
WITHOUT_EPISODES = {
    "paper/mug_in_drawer-privileged_camera-s0-b5c518d9553a", "paper/mug_in_drawer-privileged_camera-s1-00a6e30c1f4f",
    "ablations/mug_in_drawer-recon_only-s0-321766cef337", "ablations/mug_in_drawer-no_vfm-s0-37cad7cfe3d1", "ablations/mug_in_drawer-feature_blending-s0-9cb31a8a2f44",
}


def test_the_committed_tables_follow_from_their_episodes():
    problems = verify(PUBLISHED)
    assert {p.split(":")[0] for p in problems if ": no episodes" in p} <= WITHOUT_EPISODES
    assert [p for p in problems if ": no episodes" not in p] == []


@pytest.fixture
def copy(tmp_path):
    """results/paper, results/ablations and paper_comparison.md, copied to edit."""
    for directory in PUBLISHED:
        shutil.copytree(directory, tmp_path / directory.name, ignore=shutil.ignore_patterns("*.png"))
    shutil.copy(ROOT / "results" / "paper_comparison.md", tmp_path)
    return tmp_path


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

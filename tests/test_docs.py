"""The manual stays true to the code: the config reference is current, links resolve, the front page is short,
results/ holds outputs only, its sweep commands parse, and no file dates a finding by work period."""
import re
import subprocess
from pathlib import Path

from fixtures.scripts import load_script

ROOT = Path(__file__).resolve().parent.parent


def tracked_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / line for line in out.splitlines() if (ROOT / line).is_file()]


def test_configuration_reference_is_current_and_documents_every_field():
    tool = load_script(ROOT / "tools" / "config_reference.py")
    assert tool.undocumented() == []  # a new field needs its comment in mindmap/config.py
    assert (ROOT / "docs" / "configuration.md").read_text() == tool.reference_markdown(), \
        "docs/configuration.md is stale: run python tools/config_reference.py"


def test_field_comments_read_the_lines_above_beside_and_below_a_field():
    from mindmap.config import ReconstructionConfig, TrainConfig
    tool = load_script(ROOT / "tools" / "config_reference.py")
    recon, train = tool.field_comments(ReconstructionConfig), tool.field_comments(TrainConfig)
    assert recon["voxel_size"] == "metres"
    assert recon["keep_decision_frames"].startswith("... plus every frame on which a keypose was reached")
    assert "optimiser and LR schedule start fresh" in train["init_from"]  # the continuation line below it


def test_every_relative_link_in_the_docs_resolves():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+://|#|mailto:", target):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            if not path.exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert broken == []


def test_the_front_page_is_short_and_the_repo_has_no_lab_notebook():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
    files = tracked_files()
    assert [f for f in files if f.suffix == ".py" and "results" in f.relative_to(ROOT).parts[:1]] == []
    period = re.compile(r"\bsessions? ?[0-9]+", re.IGNORECASE)
    notebook = [str(f.relative_to(ROOT)) for f in files if f.suffix in (".py", ".md", ".txt", ".sh", ".json", ".toml")
                and f.name != "test_docs.py" and period.search(f.read_text(errors="ignore"))]
    assert notebook == []  # name a finding by what it found, date it if the date matters
    outside = re.compile(r"PLATFORM\.md|REFERENCE\.md|\.\./shared/")
    assert [str(f.relative_to(ROOT)) for f in files if f.suffix in (".py", ".md", ".txt", ".sh")
            and f.name != "test_docs.py" and outside.search(f.read_text(errors="ignore"))] == []


def test_every_script_and_module_path_the_repo_names_exists():
    """Every path of a tool, module or study script that the docs, the COMMAND.txt files or the code name is a file
    that is there (scripts move; their mentions must follow)."""
    named = re.compile(r"(?:tools|mindmap|experiments/studies/\w+)/[\w/]*\w\.py")
    missing = {f"{f.relative_to(ROOT)} -> {path}" for f in tracked_files() if f.suffix in (".py", ".md", ".txt", ".sh")
               if f.name != "test_docs.py"
               for path in named.findall(f.read_text(errors="ignore")) if not (ROOT / path).exists()}
    assert sorted(missing) == []


def test_every_sweep_command_in_the_docs_parses():
    """Each `python -m mindmap.sweep` line of a bash block in the README and docs/ is one the sweep's CLI accepts
    (e.g. a repeatable option such as --reuse-from given two directories after one flag)."""
    import shlex

    from mindmap.sweep import build_collect_parser, build_parser
    bad = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for block in re.findall(r"```bash\n(.*?)```", doc.read_text(), flags=re.S):
            for line in block.replace("\\\n", " ").splitlines():
                words = shlex.split(line, comments=True)
                if words[:3] != ["python", "-m", "mindmap.sweep"]:
                    continue
                collect = words[3:4] == ["collect"]
                parser = build_collect_parser() if collect else build_parser()
                try:
                    parser.parse_args(words[4:] if collect else words[3:])
                except SystemExit:
                    bad.append(f"{doc.name}: {line.strip()}")
    assert bad == []

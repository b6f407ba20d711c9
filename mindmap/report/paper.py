"""The paper's Tables 1 and 2 with our numbers beside the published ones (results/paper_comparison.md).

Reads <root>/paper/runs.csv and <root>/ablations/runs.csv (another preset: <root>/<sweep>-<preset>/), and for the
seeds of a cell neither has, <root>/paper-success1/ (rows made under an older success rule: SUPERSEDED).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mindmap import report

# Published success rates in percent (100 episodes per task), copied from the paper's Tables 1 and 2,
# section "Published results". None = not reported by the paper. "humanoid_average" is the
# value in parentheses in the paper's average column (mean over Drill in Box and Stick in Bin).
PUBLISHED = {
    "table1": {
        "mindmap": {"average": 76, "humanoid_average": 80, "cube_stacking": 47, "mug_in_drawer": 97,
                    "drill_in_box": 78, "stick_in_bin": 82},
        "diffuser_actor": {"average": 20, "humanoid_average": 18, "cube_stacking": 0, "mug_in_drawer": 46,
                           "drill_in_box": 21, "stick_in_bin": 14},
        "groot_n1": {"average": None, "humanoid_average": 54, "cube_stacking": None, "mug_in_drawer": None,
                     "drill_in_box": 46, "stick_in_bin": 62},
        "privileged_camera": {"average": 85, "humanoid_average": 85, "cube_stacking": 74, "mug_in_drawer": 97,
                              "drill_in_box": 86, "stick_in_bin": 83},
    },
    "table2": {
        "mindmap": {"average": 72, "cube_stacking": 47, "mug_in_drawer": 97},
        "recon_only": {"average": 63, "cube_stacking": 33, "mug_in_drawer": 93},
        "no_vfm": {"average": 45, "cube_stacking": 31, "mug_in_drawer": 59},
        "feature_blending": {"average": 74, "cube_stacking": 50, "mug_in_drawer": 98},
    },
}

NOT_RUNNABLE = {"groot_n1": "GR00T N1 (fine-tuned, ~2B parameters) has no offline weights and is far too "
                            "large for this machine: not runnable here, published numbers only."}
HUMANOID_TASKS = ("drill_in_box", "stick_in_bin")
CPU_PRESET = "cpu"  # the preset whose results live in results/<sweep>/ (mindmap.sweeps.definition.default_out_dir)
# Rows counted under an older success rule, moved out of their sweep's directory: they stand in only for the
# (variant, task, seed) runs not yet remade, and the table's notes list them.
SUPERSEDED = {"paper-success1": "upper bounds, counted before a humanoid success needed the object let go of "
                                "(success rule version 2)"}


@dataclass(frozen=True)
class PaperTable:
    key: str                          # key into PUBLISHED
    title: str
    sweep: str                        # the sweep whose runs.csv fills it
    rows: tuple[tuple[str, str], ...]  # (variant name, label as in the paper)
    tasks: tuple[str, ...]


TABLES = (
    PaperTable("table1", "Table 1: mindmap against the baselines", "paper",
               (("mindmap", "mindmap"), ("diffuser_actor", "3D Diffuser Actor"), ("groot_n1", "GR00T N1"),
                ("privileged_camera", "privileged external camera (3DDA)")),
               ("cube_stacking", "mug_in_drawer", "drill_in_box", "stick_in_bin")),
    PaperTable("table2", "Table 2: ablations on the arm tasks", "ablations",
               (("mindmap", "mindmap (baseline)"), ("recon_only", "reconstruction only"),
                ("no_vfm", "no VFM (RGB features)"), ("feature_blending", "feature blending (alpha 0.1)")),
               ("cube_stacking", "mug_in_drawer")),
)


def sweep_dir(root: Path, sweep: str, preset: str) -> Path:
    """Where mindmap.sweep writes a sweep's results: results/<sweep>, or results/<sweep>-<preset>."""
    return root / (sweep if preset == CPU_PRESET else f"{sweep}-{preset}")


def comparison_name(preset: str) -> str:
    """The comparison's file beside the sweeps: paper_comparison.md for cpu, paper_comparison-<preset>.md else."""
    return "paper_comparison.md" if preset == CPU_PRESET else f"paper_comparison-{preset}.md"


# ---------------------------------------------------------------- reading and merging rows

def load_sweeps(root: Path, preset: str) -> dict[str, tuple[Path, list[dict]]]:
    """{sweep: (csv path, rows)} for the paper and ablations sweeps, then SUPERSEDED's (cpu rows only); rows []
    when the CSV is absent."""
    loaded = {}
    for sweep in ("paper", "ablations", *(SUPERSEDED if preset == CPU_PRESET else ())):
        path = sweep_dir(root, sweep, preset) / "runs.csv"
        loaded[sweep] = (path, report.read_runs(path))
    return loaded


def shown(path: Path) -> Path:
    """A runs.csv as the comparison names it, its last three parts (results/paper/runs.csv), wherever root is."""
    return Path(*path.parts[-3:])


def rows_for(table: PaperTable, loaded: dict) -> tuple[list[dict], list[str]]:
    """The table's own sweep rows, plus other sweeps' rows for (variant, task) cells it lacks (SUPERSEDED rows:
    for the (variant, task, seed) runs it lacks, since they stand in for seeds not yet remade); and notes."""
    own_path, own = loaded[table.sweep]
    merged, borrowed = list(own), []
    for sweep, (path, rows) in loaded.items():
        if sweep == table.sweep:
            continue
        fields = ("variant", "task", "seed") if sweep in SUPERSEDED else ("variant", "task")
        have = {tuple(r[f] for f in fields) for r in merged}
        extra = [r for r in rows if tuple(r[f] for f in fields) not in have
                 and r["task"] in table.tasks and r["variant"] in dict(table.rows)]
        merged += extra
        seeds = {}  # (variant, task) -> the seeds taken
        for r in extra:
            seeds.setdefault((r["variant"], r["task"]), set()).add(r["seed"])
        if sweep in SUPERSEDED and seeds:
            runs = [f"{v} × {report.task_title(t)} (seeds {' '.join(map(str, sorted(s)))})"
                    for (v, t), s in sorted(seeds.items())]
            borrowed.append(f"runs taken from {shown(path)}: {', '.join(runs)}: {SUPERSEDED[sweep]}")
        elif seeds:
            borrowed.append(f"cells taken from {shown(path)}: " + ", ".join(f"{v} × {report.task_title(t)}"
                                                                       for v, t in sorted(seeds)))
    return merged, borrowed


# ---------------------------------------------------------------- markdown

def published_cell(value: int | None, humanoid: int | None = None) -> str:
    text = report.MISSING if value is None else f"{value} %"
    return text + (f" (humanoid {humanoid} %)" if humanoid is not None else "")


def table_markdown(table: PaperTable, rows: list[dict], notes: list[str], previous: list[dict] | None = None) -> str:
    """One comparison table: per column our cell (mean ± std [Wilson] {seeds}) beside the published value, and
    where `previous` (the cpu preset's rows) has that cell, its mean after it."""
    variants = [v for v, _ in table.rows]
    ours = report.aggregate(rows, variants, list(table.tasks))
    before = report.aggregate(previous, variants, list(table.tasks)) if previous is not None else None
    humanoid = [t for t in table.tasks if t in HUMANOID_TASKS]
    # the paper's average column also gives the humanoid-only average, where the table mixes both kinds
    ours_humanoid = report.aggregate(rows, variants, humanoid) if 0 < len(humanoid) < len(table.tasks) else None
    columns = ["average"] + [report.task_title(t) for t in table.tasks]
    lines = [f"## {table.title}", "",
             "| method | " + " | ".join(f"{c} (ours) | {c} (paper)" for c in columns) + " |",
             "|---" * (2 * len(columns) + 1) + "|"]
    missing, published = [], PUBLISHED[table.key]
    for variant, label in table.rows:
        paper = published[variant]
        paper_cells = [published_cell(paper["average"], paper.get("humanoid_average"))]
        paper_cells += [published_cell(paper[t]) for t in table.tasks]
        if variant in NOT_RUNNABLE:
            our_cells = ["not runnable here"] + ["n/a"] * len(table.tasks)
        else:
            our_cells = [_our_average(ours, ours_humanoid, variant, len(table.tasks))]
            our_cells += [report.format_cell(ours.cells[(variant, t)]) for t in table.tasks]
            if before is not None:  # an average only beside an average over the same tasks
                whole = ours.average_tasks[variant] == len(table.tasks)
                cells = [before.average[variant] if whole else None] + [before.cells[(variant, t)] for t in table.tasks]
                our_cells = [o + (f"; {CPU_PRESET} {report.percent(c.mean)} %" if c and c.has_data else "")
                             for o, c in zip(our_cells, cells)]
            missing += _missing_cells(ours, variant, table.tasks)
        pairs = [f"{o} | {p}" for o, p in zip(our_cells, paper_cells)]
        lines.append(f"| {label} | " + " | ".join(pairs) + " |")
    lines += ["", *_notes(table, ours, missing, notes)]
    return "\n".join(lines) + "\n"


def _missing_cells(ours: report.Table, variant: str, tasks: tuple[str, ...]) -> list[str]:
    """`variant × Task` for cells without a finished run; one entry when the whole row is missing."""
    cells = [ours.cells[(variant, t)] for t in tasks]
    if not any(c.has_data for c in cells) and not any(c.failed for c in cells):
        return [f"{variant} (all tasks)"]
    return [f"{variant} × {report.task_title(t)}" + (f" ({c.failed} failed)" if c.failed else "")
            for t, c in zip(tasks, cells) if not c.has_data]


def _our_average(ours: report.Table, ours_humanoid: report.Table | None, variant: str, n_tasks: int) -> str:
    text = report.format_cell(ours.average[variant], report.partial_note(ours.average_tasks[variant], n_tasks))
    if ours_humanoid is not None and ours_humanoid.average[variant].has_data:
        text += f" (humanoid {report.percent(ours_humanoid.average[variant].mean)} %)"
    return text


def _notes(table: PaperTable, ours: report.Table, missing: list[str], notes: list[str]) -> list[str]:
    lines = []
    for variant, _ in table.rows:
        if variant in NOT_RUNNABLE:
            lines.append(f"- {NOT_RUNNABLE[variant]}")
    if missing:
        lines.append(f"- missing runs ({report.MISSING}): " + ", ".join(missing))
    if ours.failures:
        lines.append(f"- failed runs: {len(ours.failures)} (not counted; a resumed sweep retries them)")
    lines += [f"- {n}" for n in notes]
    return lines


LEGEND = ("Ours: mean success over seeds ± sample std over seeds [95 % Wilson interval on pooled episodes] "
          "{95 % interval with training seeds as the units: a hierarchical bootstrap, seeds then episodes}; "
          "average = mean of the task means. Paper: 100 episodes per task (its Tables 1 and 2). Our tasks "
          "are robosuite/MuJoCo analogues of the paper's IsaacLab tasks, trained at the preset's scale, "
          "so compare trends and orderings, not absolute values.")


def comparison_markdown(loaded: dict, previous: dict | None = None) -> str:
    """Both tables, the sources they were read from, and the legend; with `previous` (load_sweeps of the cpu
    preset), each of our cells followed by the cpu preset's mean."""
    sources = [f"- {sweep}: {shown(path)}" + ("" if rows else " (not found or empty)")
               for sweep, (path, rows) in loaded.items()]
    legend = LEGEND + ("" if previous is None else f" `; {CPU_PRESET} N %`: the cell's mean at the {CPU_PRESET} "
                       f"preset (results/paper, results/ablations), the previous preset.")
    parts = ["# mindmap: our results beside the published ones", "", legend, "", "Sources:", *sources, ""]
    for table in TABLES:
        rows, notes = rows_for(table, loaded)
        parts.append(table_markdown(table, rows, notes, None if previous is None else rows_for(table, previous)[0]))
    return "\n".join(parts)


def comparison_for(root: Path, preset: str) -> str:
    """The comparison of a preset's tables under root; a preset other than cpu shows the cpu means beside its own."""
    previous = None if preset == CPU_PRESET else load_sweeps(root, CPU_PRESET)
    return comparison_markdown(load_sweeps(root, preset), previous)

"""Print the README's quick-start commands, one per line, so CI runs exactly what a newcomer is told to run.

    python3 tools/readme_commands.py [README.md [MARKER]]

They are the lines of the first ```bash block after the "<!-- quick start" marker (or "<!-- MARKER", e.g.
"on slurm" for the Slurm section's). Exit 2 when there is none.
"""
import sys
from pathlib import Path

MARKER = "<!-- quick start"


def quick_start_commands(text: str, marker: str = MARKER) -> list[str]:
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith(marker)), None)
    if start is None:
        return []
    fence = next((i for i in range(start + 1, len(lines)) if lines[i].strip() == "```bash"), None)
    if fence is None:
        return []
    commands = []
    for line in lines[fence + 1:]:
        if line.strip() == "```":
            return commands
        if line.strip() and not line.lstrip().startswith("#"):
            commands.append(line.strip())
    return []  # an unclosed block is not a quick start


if __name__ == "__main__":
    readme = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "README.md")
    marker = f"<!-- {sys.argv[2]}" if len(sys.argv) > 2 else MARKER
    found = quick_start_commands(readme.read_text(encoding="utf-8"), marker)
    if not found:
        print(f"error: {readme}: no ```bash block after a '{marker}' line", file=sys.stderr)
        sys.exit(2)
    print("\n".join(found))

"""MIKASA-Robo memory tasks (ManiSkill3 / SAPIEN 3) behind the project's TaskEnv interface: a task family built by
others to need memory. Needs the mikasa extra: `bash tools/setup_mikasa.sh` (docs/tasks.md, "MIKASA-Robo")."""

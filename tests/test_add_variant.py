"""Does exactly what the README's "Add your variant" section says."""
import subprocess
import sys
import textwrap


def test_readme_recipe(tmp_path):
    (tmp_path / "my_variants.py").write_text(textwrap.dedent('''
        from dataclasses import replace
        from mindmap.variants import variant

        @variant("mindmap_small_voxels")
        def mindmap_small_voxels(cfg):  # 5 mm voxels instead of 1 cm
            return replace(cfg, reconstruction=replace(cfg.reconstruction, voxel_size=0.005))
    '''))
    for spec in ("my_variants", str(tmp_path / "my_variants.py")):
        result = subprocess.run(
            [sys.executable, "-m", "mindmap.sweep", "ablations", "--import", spec,
             "--variants", "mindmap", "mindmap_small_voxels", "--tasks", "cube_stacking", "--dry-run"],
            capture_output=True, text=True, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        assert result.stdout.count("mindmap_small_voxels") == 3  # seeds 0 1 2
        assert result.stdout.strip().endswith("6 runs (ablations, preset cpu)")


def test_user_variant_really_changes_the_config(tmp_path, monkeypatch):
    (tmp_path / "coarse.py").write_text(
        "from dataclasses import replace\nfrom mindmap.variants import variant\n"
        "@variant('coarse_test_variant')\n"
        "def coarse(cfg):\n    return replace(cfg, reconstruction=replace(cfg.reconstruction, voxel_size=0.02))\n")
    from mindmap.registry import import_user_module
    from mindmap.variants import build_config
    import_user_module(str(tmp_path / "coarse.py"))
    assert build_config("cube_stacking", "coarse_test_variant").reconstruction.voxel_size == 0.02

"""Feature extractors (dinov2_vits14, rgb, radio) and the PCA reduction. Small inputs: < 60 s on 2 cores."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch
from fixtures.scripts import load_script

from mindmap.config import FeaturesConfig
from mindmap.features import dinov2, feature_pixel_centres, make_extractor, radio
from mindmap.features.pca import PCA
from mindmap.registry import RegistryError

ROOT = Path(__file__).resolve().parents[1]


def structured_image(size: int = 56) -> np.ndarray:
    """Deterministic uint8 (2, size, size, 3): gradients plus a disc, no RNG (stable checksum)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64) / size
    disc = ((xx - 0.4) ** 2 + (yy - 0.6) ** 2 < 0.06)[..., None]
    a = np.where(disc, [0.9, 0.2, 0.1], np.stack([xx, yy, 1 - xx], -1))
    b = np.where(disc[::-1, ::-1], [0.1, 0.3, 0.8], np.stack([yy, 0.5 * xx, xx * yy], -1))
    return (np.stack([a, b]) * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def dino(tmp_path_factory):
    """dinov2 at input 56 (4x4 patches) converted from ONNX into an empty cache, as on fresh CI."""
    with pytest.MonkeyPatch.context() as mp:
        cache = tmp_path_factory.mktemp("cache")
        mp.setenv("MINDMAP_CACHE", str(cache))
        mp.setattr(dinov2, "_MODELS", {})
        extractor = make_extractor(FeaturesConfig(extractor="dinov2_vits14", input_size=56, batch_size=2))
        assert (cache / "dinov2_vits14.pt").is_file()
        yield extractor


# ---------------------------------------------------------------- dinov2

def test_dinov2_shapes_and_determinism(dino):
    x = structured_image()
    f = dino.extract(np.concatenate([x, x[:1]]))  # 3 images through batch_size 2: two chunks
    assert f.shape == (3, 4, 4, 384) and f.dtype == np.float32
    assert (dino.stride, dino.dim, dino.grid) == (14, 384, (4, 4))
    assert np.isfinite(f).all()
    np.testing.assert_allclose(f[2], f[0], atol=1e-5)  # same image, other chunk: same features
    np.testing.assert_array_equal(dino.extract(x), dino.extract(x))
    # any H x W is resized to input_size: grid stays 4x4
    assert dino.extract(np.zeros((1, 30, 70, 3), np.uint8)).shape == (1, 4, 4, 384)


def test_dinov2_weights_come_from_onnx(dino):
    import onnx
    from onnx import numpy_helper

    init = {t.name: t for t in onnx.load(str(dinov2.onnx_path())).graph.initializer}
    cls = numpy_helper.to_array(init["backbone.embeddings.cls_token"])
    np.testing.assert_array_equal(dino.model.cls_token.numpy(), cls)
    # cache hit returns the same weights without reconverting
    sd = dinov2.load_state_dict()
    assert torch.equal(sd["blocks.11.fc2.weight"], dino.model.blocks[11].fc2.weight)


def test_dinov2_reproduces_stored_checksum(dino):
    """A few outputs computed once at conversion time (verified against onnxruntime, 2e-5)."""
    f = dino.extract(structured_image())
    np.testing.assert_allclose(f[0, 1, 2, :4], CHECKSUM_A, atol=2e-3)
    np.testing.assert_allclose(f[1, 3, 0, 100:104], CHECKSUM_B, atol=2e-3)


CHECKSUM_A = [-0.97899, 3.15643, -0.41882, -1.8564]
CHECKSUM_B = [0.00354, 1.36043, 3.72899, -0.40843]


def test_dinov2_matches_onnxruntime(dino):
    """Our PyTorch port against the ONNX graph it was read from, run by onnxruntime (a test dependency)."""
    tool = load_script(ROOT / "tools" / "verify_dinov2.py")
    diff, scale = tool.max_abs_diff(tool.onnx_session(dinov2.onnx_path()), dino.model, structured_image())
    assert diff < 1e-3 and scale > 1


def test_dinov2_features_depend_on_context_not_only_colour(dino):
    """Same colours, same patch (0, 0), different surroundings: a colour-only feature could not tell."""
    a = np.zeros((1, 56, 56, 3), np.uint8)
    a[..., 0] = 200
    b = a.copy()
    b[:, 28:, 28:] = (0, 0, 200)
    fa, fb = dino.extract(a)[0, 0, 0], dino.extract(b)[0, 0, 0]
    assert np.abs(fa - fb).max() > 0.1


# ---------------------------------------------------------------- rgb

def test_rgb_patch_means_and_stride():
    e = make_extractor(FeaturesConfig(extractor="rgb", input_size=56))
    assert (e.stride, e.dim, e.grid) == (14, 3, (4, 4))  # same grid as dinov2 at input 56
    x = np.zeros((2, 56, 56, 3), np.uint8)
    x[0, 14:28, 42:56] = 255  # feature pixel (1, 3)
    f = e.extract(x)
    assert f.shape == (2, 4, 4, 3) and f.dtype == np.float32
    i, j = np.unravel_index(f[0, ..., 0].argmax(), f.shape[1:3])
    assert (i, j) == (1, 3) and f[0, 1, 3].min() > 0.99 and f[1].max() == 0
    # the documented mapping puts feature pixel (1, 3) at the centre of the lit region
    np.testing.assert_allclose(feature_pixel_centres(4, 4, 56, 56)[1, 3], [49.0, 21.0])


def test_rgb_non_square_image():
    e = make_extractor(FeaturesConfig(extractor="rgb", input_size=28))
    f = e.extract(np.full((1, 48, 64, 3), 128, np.uint8))
    assert f.shape == (1, 2, 2, 3)
    np.testing.assert_allclose(f, 128 / 255, atol=1e-5)


# ---------------------------------------------------------------- radio

def test_radio_fails_fast_with_alternatives(monkeypatch):
    monkeypatch.setattr(radio, "online", lambda timeout=2.0: False)
    with pytest.raises(RuntimeError, match="dinov2_vits14.*rgb"):
        make_extractor(FeaturesConfig(extractor="radio", input_size=224))


def test_radio_real_probe_is_quick_offline():
    start = time.monotonic()
    is_online = radio.online()
    assert time.monotonic() - start < 3.0
    if is_online:
        pytest.skip("network available: not downloading AM-RADIO in a unit test")
    with pytest.raises(RuntimeError, match="internet"):
        make_extractor(FeaturesConfig(extractor="radio", input_size=224))


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("bad", [np.zeros((1, 56, 56, 3), np.float32), np.zeros((56, 56, 3), np.uint8),
                                 np.zeros((1, 56, 56, 4), np.uint8), [[[[0, 0, 0]]]]])
def test_bad_rgb_raises_value_error(bad):
    e = make_extractor(FeaturesConfig(extractor="rgb", input_size=56))
    with pytest.raises(ValueError, match="rgb"):
        e.extract(bad)


def test_bad_config():
    with pytest.raises(ValueError, match="input_size"):
        make_extractor(FeaturesConfig(extractor="rgb", input_size=50))
    with pytest.raises(RegistryError):
        make_extractor(FeaturesConfig(extractor="dino"))


# ---------------------------------------------------------------- PCA

def low_rank(n=500, c=32, r=4, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, r)) * [5, 3, 2, 1]) @ rng.normal(size=(r, c)) + rng.normal(size=c)


def test_pca_reconstructs_low_rank_data(tmp_path):
    x = low_rank()
    pca = PCA.fit(x, 4)
    assert pca.components.shape == (4, 32) and pca.components.dtype == np.float32
    y = pca.transform(x.astype(np.float32))
    assert y.shape == (500, 4) and y.dtype == np.float32
    np.testing.assert_allclose(pca.inverse_transform(y), x, atol=1e-3)
    np.testing.assert_allclose(pca.components @ pca.components.T, np.eye(4), atol=1e-5)
    assert np.all(np.diff(pca.variance) <= 0)
    loaded = PCA.load(pca.save(tmp_path / "pca.npz"))
    np.testing.assert_array_equal(loaded.components, pca.components)
    np.testing.assert_array_equal(loaded.transform(x[:3]), pca.transform(x[:3]))
    assert pca.transform(x[:6].reshape(2, 3, 32)).shape == (2, 3, 4)  # any leading shape


def test_pca_sign_is_deterministic():
    x = low_rank()
    a = PCA.fit(x, 3)
    b = PCA.fit(x[::-1] * 1.0, 3)  # row order and float noise must not flip signs
    np.testing.assert_allclose(a.components, b.components, atol=1e-5)
    pivot = np.abs(a.components).argmax(1)
    assert (a.components[np.arange(3), pivot] > 0).all()


def test_pca_bad_arguments():
    with pytest.raises(ValueError, match="dim"):
        PCA.fit(low_rank(), 33)
    with pytest.raises(ValueError, match="features"):
        PCA.fit(np.zeros(10), 1)
    with pytest.raises(ValueError, match="features"):
        PCA.fit(low_rank(), 4).transform(np.zeros((2, 5)))


def test_resized_extractor_shares_the_model_and_changes_only_the_grid():
    e = make_extractor(FeaturesConfig(extractor="dinov2_vits14", input_size=56, batch_size=2))
    fine = e.resized(112)
    assert fine.model is e.model and fine.grid == (8, 8) and e.grid == (4, 4) and fine.cfg.input_size == 112
    rgb = np.random.default_rng(0).integers(0, 255, (1, 64, 64, 3), dtype=np.uint8)
    assert fine.extract(rgb).shape == (1, 8, 8, fine.dim) and e.extract(rgb).shape == (1, 4, 4, e.dim)
    with pytest.raises(ValueError, match="input_size=100"):
        e.resized(100)

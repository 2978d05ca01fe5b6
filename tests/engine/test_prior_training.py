"""Prior training: data preprocessing, augmentation, loss, exact resume, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from roshi_engine.body.fk import fk_numpy
from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.body.topology import MIRROR
from roshi_engine.errors import InputFileError
from roshi_engine.geometry.so3 import quat_to_matrix, random_quat
from roshi_engine.pose.prior import data as pdata
from roshi_engine.pose.prior.config import DenoiserConfig
from roshi_engine.pose.prior.train import (TrainConfig, denoising_loss, loss_weight_t,
                                           train_on_data)
from roshi_engine.pose.prior.schedule import cosine_alpha_bar

torch.set_num_threads(1)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "motion" / "bandai-namco"
CLIP_A = DATA / "dataset-1" / "dataset-1_walk_normal_001.bvh"
CLIP_B = DATA / "dataset-2" / "dataset-2_run_normal_002.bvh"
needs_data = pytest.mark.skipif(not (CLIP_A.is_file() and CLIP_B.is_file()),
                                reason="Bandai Namco BVH data not available")


def tiny() -> DenoiserConfig:
    return DenoiserConfig(d_latent=32, d_feedforward=64, num_heads=4, encoder_layers=1,
                          decoder_layers=1, include_hands=False, d_noise_emb=16, name="tiny")


def synthetic_data(tmp_path: Path, clips=(40, 9, 25), seed=0) -> pdata.TrainingData:
    """A TrainingData built from random arrays (no BVH parsing)."""
    rng = np.random.default_rng(seed)
    n = sum(clips)
    q = random_quat(rng, (n, 21)) * 0.0
    q[..., 0] = 1.0
    q = q + 0.1 * rng.normal(size=q.shape)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    T = np.zeros((n, 7))
    T[:, :4] = random_quat(rng, n)
    T[:, 4:] = rng.normal(size=(n, 3)) + [0, 0, 1.5]
    lens = np.array(clips)
    arrays = dict(quats_local=q.astype(np.float32), T_world_cpf=T,
                  contacts=(rng.random((n, 21)) < 0.3).astype(np.uint8),
                  clip_start=np.concatenate([[0], np.cumsum(lens)[:-1]]), clip_len=lens,
                  floor_z=np.zeros(len(clips)), height_m=np.full(len(clips), 1.7),
                  names=np.array([f"c{i}.bvh" for i in range(len(clips))]),
                  meta=np.array(json.dumps({"key": "synthetic", "skipped": []})))
    path = tmp_path / "synthetic.npz"
    np.savez(path, **arrays)
    return pdata.TrainingData.load(path)


# --------------------------------------------------------------------------------------------
# augmentation and windows
# --------------------------------------------------------------------------------------------


def test_mirroring_matches_mirrored_forward_kinematics() -> None:
    rng = np.random.default_rng(1)
    sk = default_skeleton(1.75)   # symmetric
    q_local = random_quat(rng, (3, 21))
    T_root = np.concatenate([random_quat(rng, 3), rng.normal(size=(3, 3))], -1)
    joints, _ = fk_numpy(quat_to_matrix(T_root[:, :4]), T_root[:, 4:], quat_to_matrix(q_local),
                         sk.offsets_m)
    Tm = pdata._mirror_T(T_root)
    qm = pdata._mirror_quats(q_local)
    jm, _ = fk_numpy(quat_to_matrix(Tm[:, :4]), Tm[:, 4:], quat_to_matrix(qm), sk.offsets_m)
    expected = joints[:, list(MIRROR)] * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(jm, expected, atol=1e-9)
    # mirroring twice is the identity
    np.testing.assert_allclose(pdata._mirror_quats(qm), q_local)


def test_sampler_windows_masks_and_determinism(tmp_path: Path) -> None:
    data = synthetic_data(tmp_path)
    s1 = pdata.WindowSampler(data, tiny(), window=16, seed=3)
    s2 = pdata.WindowSampler(data, tiny(), window=16, seed=3)
    x1, c1, m1 = s1.sample(64)
    x2, c2, m2 = s2.sample(64)
    assert x1.shape == (64, 16, 226) and c1.shape == (64, 16, 22) and m1.dtype == torch.bool
    assert x1.dtype == c1.dtype == torch.float32
    torch.testing.assert_close(x1, x2)
    # the 9-frame clip yields padded windows: mask false on the tail
    assert (~m1).any() and m1[:, :9].all()
    # state round trip continues the same stream
    st = s1.state()
    a = s1.sample(4)[0]
    s1.set_state(st)
    torch.testing.assert_close(s1.sample(4)[0], a)


def test_loss_ignores_masked_frames_and_weights() -> None:
    cfg = tiny()
    x0 = torch.randn(2, 5, 226)
    mask = torch.ones(2, 5, dtype=torch.bool)
    mask[1, 3:] = False
    pred = x0.clone()
    pred[1, 3:] += 10.0     # errors only on masked frames
    w = torch.ones(2)
    loss, terms = denoising_loss(pred, x0, mask, w, cfg, TrainConfig().loss_weights)
    assert float(loss) == 0.0 and terms["rot_mse"] == 0.0
    pred[0, 0, 20] += 1.0
    loss, terms = denoising_loss(pred, x0, mask, w, cfg, TrainConfig().loss_weights)
    assert terms["body_rotmats"] == pytest.approx(1.0 / 189 / 8)
    assert float(loss) == pytest.approx(terms["body_rotmats"])
    wt = loss_weight_t(cosine_alpha_bar())
    assert wt.shape == (1000,) and float(wt[0]) == pytest.approx(1.0)
    assert float(wt[-1]) == pytest.approx(0.01, abs=1e-4) and torch.all(wt[1:] <= wt[:-1])


def test_lr_schedule() -> None:
    tc = TrainConfig(steps=100, warmup_steps=10, learning_rate=1e-3, min_lr_fraction=0.1)
    assert tc.lr_at(0) == pytest.approx(1e-4)
    assert tc.lr_at(9) == pytest.approx(1e-3)
    assert tc.lr_at(99) == pytest.approx(1e-4, rel=0.01)
    assert tc.lr_at(20, progress=1.0) == pytest.approx(1e-4)


# --------------------------------------------------------------------------------------------
# training and exact resume
# --------------------------------------------------------------------------------------------


def test_resume_is_exact(tmp_path: Path) -> None:
    data = synthetic_data(tmp_path)
    tc = TrainConfig(steps=4, batch_size=3, window=16, checkpoint_every=2, log_every=1,
                     warmup_steps=2)
    quiet = lambda s: None  # noqa: E731
    s = train_on_data(data, tmp_path / "full", cfg=tiny(), train=tc, log=quiet)
    assert s.step == 4 and s.stopped == "done"
    # the same run in two halves
    train_on_data(data, tmp_path / "half", cfg=tiny(), train=TrainConfig(**{**tc.__dict__, "steps": 2}),
                  log=quiet)
    with pytest.raises(InputFileError, match="resume"):
        train_on_data(data, tmp_path / "half", cfg=tiny(), train=tc, log=quiet)
    train_on_data(data, tmp_path / "half", cfg=tiny(), train=tc, resume=True, log=quiet)
    from safetensors.torch import load_file
    a = load_file(str(tmp_path / "full" / "prior.safetensors"))
    b = load_file(str(tmp_path / "half" / "prior.safetensors"))
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=0, rtol=0)
    st = json.loads((tmp_path / "half" / "train_state.json").read_text())
    assert st["step"] == 4 and [h["step"] for h in st["history"]] == [1, 2, 3, 4]
    log_lines = (tmp_path / "half" / "train_log.jsonl").read_text().splitlines()
    assert [json.loads(line)["step"] for line in log_lines] == [1, 2, 3, 4]
    # the result is a loadable prior
    from roshi_engine.pose.prior.checkpoint import load_prior
    p = load_prior(tmp_path / "half")
    assert p.config == tiny() and p.card["steps"] == 4


def test_resume_rejects_another_config(tmp_path: Path) -> None:
    data = synthetic_data(tmp_path)
    tc = TrainConfig(steps=1, batch_size=2, window=8)
    train_on_data(data, tmp_path / "r", cfg=tiny(), train=tc, log=lambda s: None)
    other = DenoiserConfig(**{**tiny().to_dict(), "d_feedforward": 32})
    with pytest.raises(InputFileError, match="config"):
        train_on_data(data, tmp_path / "r", cfg=other, train=tc, resume=True, log=lambda s: None)


def test_training_reduces_the_loss_on_one_window(tmp_path: Path) -> None:
    """Overfitting a fixed tiny batch must lower the unweighted rotation error."""
    data = synthetic_data(tmp_path, clips=(20,))
    cfg = tiny()
    from roshi_engine.pose.prior.denoiser import Denoiser
    torch.manual_seed(0)
    model = Denoiser(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    x0, cond, mask = pdata.WindowSampler(data, cfg, window=16, seed=0).sample(2)
    t = torch.tensor([0, 1])
    first = None
    for _ in range(60):
        pred = model(x0 * 0.99, t, cond, mask)
        loss, terms = denoising_loss(pred, x0, mask, torch.ones(2), cfg, TrainConfig().loss_weights)
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = terms["rot_mse"] if first is None else first
    assert terms["rot_mse"] < 0.3 * first


# --------------------------------------------------------------------------------------------
# clip selection, preprocessing and the cache (real data)
# --------------------------------------------------------------------------------------------


def test_select_clips_split_file_and_filters(tmp_path: Path) -> None:
    root = tmp_path / "mocap"
    for name in ("dataset-1_walk_normal_001.bvh", "dataset-1_walk_old_001.bvh",
                 "dataset-1_bow_normal_001.bvh", "dataset-2_run_happy_002.bvh", "other.bvh"):
        (root / "sub").mkdir(parents=True, exist_ok=True)
        (root / "sub" / name).write_text("")
    names = [n for _, n in pdata.select_clips([root])]
    # benchmark split: old (test style) and bow (test content) are not train; other names are kept
    assert names == ["sub/dataset-1_walk_normal_001.bvh", "sub/dataset-2_run_happy_002.bvh",
                     "sub/other.bvh"]
    split = tmp_path / "split.json"
    split.write_text(json.dumps({"train": ["dataset-1_bow_normal_001.bvh", "sub/other.bvh"],
                                 "dev": [], "test": []}))
    assert [n for _, n in pdata.select_clips([root], split_file=split)] == [
        "sub/dataset-1_bow_normal_001.bvh", "sub/other.bvh"]
    assert [n for _, n in pdata.select_clips([root], exclude=["*run*"], exclude_styles=["normal"])] \
        == ["sub/other.bvh"]
    assert [n for _, n in pdata.select_clips([root], include=["dataset-2*"])] == [
        "sub/dataset-2_run_happy_002.bvh"]
    with pytest.raises(InputFileError):
        pdata.select_clips([tmp_path / "missing"])
    split.write_text("[]")
    with pytest.raises(InputFileError, match="split"):
        pdata.select_clips([root], split_file=split)


@needs_data
def test_clip_arrays_on_real_mocap() -> None:
    c = pdata.clip_arrays(CLIP_A)
    T = c.quats_local.shape[0]
    assert c.quats_local.shape == (T, 21, 4) and c.T_world_cpf.shape == (T, 7)
    assert c.fps == pytest.approx(30.0, abs=0.1)
    np.testing.assert_allclose(np.linalg.norm(c.quats_local, axis=-1), 1.0, atol=1e-5)
    h = c.T_world_cpf[:, 6] - c.floor_z
    assert 1.2 < np.median(h) < 1.9          # standing/walking CPF height
    assert 1.2 <= c.height_m <= 2.2
    feet = c.contacts[:, [6, 7, 9, 10]]
    assert 0.2 < feet.mean() < 0.95          # walking: feet in contact much of the time
    assert c.contacts[:, [0, 1, 2, 3, 4, 5, 8, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]].sum() == 0


@needs_data
def test_cache_is_built_once_and_rebuilt_when_clips_change(tmp_path: Path) -> None:
    clips = [(CLIP_A, CLIP_A.name), (CLIP_B, CLIP_B.name)]
    cache = tmp_path / "cache.npz"
    msgs: list[str] = []
    d1 = pdata.load_or_build_cache(clips, cache, log=msgs.append)
    assert d1.num_clips == 2 and any("preprocessing" in m for m in msgs)
    with np.load(cache, allow_pickle=False) as z:   # loads without pickle
        assert set(z.files) >= {"quats_local", "T_world_cpf", "contacts", "meta"}
    msgs.clear()
    d2 = pdata.load_or_build_cache(clips, cache, log=msgs.append)
    assert any("using cache" in m for m in msgs) and d2.num_frames == d1.num_frames
    msgs.clear()
    d3 = pdata.load_or_build_cache(clips[:1], cache, log=msgs.append)
    assert any("stale" in m for m in msgs) and d3.num_clips == 1


@needs_data
def test_cli_prior_train_and_info(tmp_path: Path, capsys) -> None:
    from roshi_engine.cli import main
    out = tmp_path / "prior"
    rc = main(["prior", "train", "--bvh", str(DATA), "--out", str(out), "--steps", "2",
               "--batch-size", "2", "--include", CLIP_A.name, "--include", CLIP_B.name,
               "--threads", "1", "--json"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "step 2/2" in text and "it/s" in text and "ETA" in text
    summary = json.loads(text.strip().splitlines()[-1])
    assert summary["step"] == 2 and summary["clips"] == 2
    assert (out / "prior.safetensors").is_file() and (out / "train_data.npz").is_file()
    assert main(["prior", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["kind"] == "roshi" and info["config"]["name"] == "small"
    # a second run into the same folder without --resume is a user error (exit 2)
    rc = main(["prior", "train", "--bvh", str(DATA), "--out", str(out), "--steps", "2",
               "--include", CLIP_A.name])
    assert rc == 2

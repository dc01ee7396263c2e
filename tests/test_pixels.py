"""The image latent model, ARN, pixel datasets, the renderer and the pixel mode prior."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from ilpo.config import DatasetConfig
from ilpo.data.datasets import (
    Dataset,
    DatasetError,
    inspect_dataset,
    load_dataset,
    record_dataset,
    save_dataset,
)
from ilpo.data.pixels import (
    PCA_COMPONENTS,
    pool_frames,
    prior_points,
    reduce_transitions,
    render_pixel_dataset,
    stack_indices,
)
from ilpo.environments import pong
from ilpo.environments.registry import make_env
from ilpo.losses import latent_losses, min_loss, pretrain_loss
from ilpo.networks.pixel import (
    PairDeconv,
    PixelActionRemapper,
    PixelBatches,
    PixelCode,
    PixelLatentModel,
    channel_plan,
    check_model_fits,
    delta_target,
    latent_errors,
    make_action_remapper,
    make_latent_model,
    scale_frames,
    transition_batches,
)
from ilpo.networks.vector import LatentModel

SHAPE = (16, 16, 2)  # tiny images: 4 convs, 15-30-60-120 channels


def frames(b: int, shape: tuple[int, ...] = SHAPE, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (b, *shape), generator=g, dtype=torch.uint8)


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    # Convolutions on two busy cores: a second intra-op thread makes them several times slower.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def model() -> PixelLatentModel:
    torch.manual_seed(0)
    return PixelLatentModel(SHAPE, 3)


# ----------------------------------------------------------------------------------- shapes


def test_channels_follow_the_reference_down_to_a_1x1_bottleneck() -> None:
    assert channel_plan(64) == [15, 30, 60, 120, 120, 120]
    assert channel_plan(16) == [15, 30, 60, 120]
    for bad in (84, 1, 48):
        with pytest.raises(ValueError, match="power of two"):
            channel_plan(bad)


def test_every_output_has_its_shape(model: PixelLatentModel) -> None:
    s = frames(5)
    logits, predictions = model(s)
    assert logits.shape == (5, 3) and predictions.shape == (5, 3, 16 * 16 * 2)
    features = model.encode_features(s)
    assert features.code.shape == (5, 120)
    assert [tuple(t.shape[1:]) for t in features.skips] == [(15, 8, 8), (30, 4, 4), (60, 2, 2)]
    assert torch.equal(model.encode(s), features.code)
    assert model.predict_deltas(features).shape == (5, 3, 2, 16, 16)
    assert model.policy_logits(features.code).shape == (5, 3)
    assert model.greedy_latent(s).shape == (5,)
    assert latent_errors(model, s, frames(5, seed=1)).shape == (5, 3)
    arn = PixelActionRemapper(SHAPE, 3, 4)
    assert arn(s, torch.tensor([0, 1, 2, 0, 1])).shape == (5, 4)


def test_the_paper_size_runs_with_six_latents() -> None:
    model = PixelLatentModel((64, 64, 2), 6)
    logits, predictions = model(frames(2, (64, 64, 2)))
    assert logits.shape == (2, 6) and predictions.shape == (2, 6, 64 * 64 * 2)


def test_predict_deltas_refuses_the_bare_code(model: PixelLatentModel) -> None:
    with pytest.raises(TypeError, match="encode_features"):
        model.predict_deltas(model.encode(frames(2)))  # type: ignore[arg-type]


# --------------------------------------------------------------------- the decoder, checked


def naive_deltas(model: PixelLatentModel, s: torch.Tensor, z: int) -> torch.Tensor:
    """G(s, z) for one z the textbook way: concatenations and plain transposed convs."""

    def deconv(layer: PairDeconv, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        weight = torch.cat([layer.a.weight, layer.b.weight], dim=0)  # (in_a + in_b, out, 4, 4)
        return F.conv_transpose2d(torch.cat([a, b], 1), weight, layer.a.bias, 2, 1)

    x = scale_frames(s)
    acts = []
    for i, conv in enumerate(model.encoder.convs):
        x = conv(x if i == 0 else F.leaky_relu(x, 0.2))
        acts.append(x)
    code = acts[-1]
    one_hot = F.one_hot(torch.full((s.shape[0],), z), model.n_latents).float()
    h_z = F.leaky_relu(model.z_embed(one_hot), 0.2)[:, :, None, None]
    y = deconv(model.decoder[0], h_z, F.leaky_relu(code, 0.2))
    for layer, skip in zip(model.decoder[1:], reversed(acts[:-1]), strict=True):
        y = deconv(layer, F.relu(y), F.relu(skip))
    return y


def test_batched_decoding_of_all_latents_equals_one_latent_at_a_time(
    model: PixelLatentModel,
) -> None:
    s = frames(4)
    with torch.no_grad():
        batched = model.predict_deltas(model.encode_features(s))
        for z in range(3):
            torch.testing.assert_close(batched[:, z], naive_deltas(model, s, z))


def test_skip_connections_carry_the_encoder_activations(model: PixelLatentModel) -> None:
    s = frames(2)
    features = model.encode_features(s)
    skips = [t.detach().requires_grad_(True) for t in features.skips]
    out = model.predict_deltas(PixelCode(features.code.detach(), tuple(skips)))
    out.pow(2).sum().backward()
    for skip in skips:  # every skip reaches the output
        assert skip.grad is not None and skip.grad.abs().sum() > 0
    with torch.no_grad():  # zeroing the finest skip changes the prediction
        cut = PixelCode(features.code, (torch.zeros_like(skips[0]), *features.skips[1:]))
        assert not torch.allclose(model.predict_deltas(cut), out)


def test_weights_are_normal_002_and_biases_zero() -> None:
    model = PixelLatentModel((64, 64, 2), 6)
    convs = [
        m for m in model.modules() if isinstance(m, torch.nn.Conv2d | torch.nn.ConvTranspose2d)
    ]
    weights = torch.cat([m.weight.detach().flatten() for m in convs])
    assert weights.numel() > 10**6
    assert abs(weights.mean().item()) < 1e-3 and abs(weights.std().item() - 0.02) < 5e-4
    assert all(m.bias is None or not m.bias.any() for m in convs)
    assert not model.policy_head.bias.any() and not model.z_embed.bias.any()


# -------------------------------------------------------------------------- delta and losses


def test_delta_target_is_in_the_model_layout_and_scale() -> None:
    s, s_next = frames(3), frames(3, seed=1)
    delta = delta_target(s, s_next)
    assert delta.shape == (3, 2 * 16 * 16)
    x, x_next = scale_frames(s), scale_frames(s_next)
    assert x.shape == (3, 2, 16, 16) and x.min() >= -1 and x.max() <= 1
    torch.testing.assert_close(x + delta.view(3, 2, 16, 16), x_next)
    assert delta.abs().max() <= 2
    assert torch.equal(
        scale_frames(torch.full((1, 2, 2, 1), 255, dtype=torch.uint8)), torch.ones(1, 1, 2, 2)
    )


def test_a_tiny_model_overfits_one_transition_delta() -> None:
    torch.manual_seed(0)
    model = PixelLatentModel((8, 8, 1), 2, base=4)
    s = torch.zeros(1, 8, 8, 1, dtype=torch.uint8)
    s[0, 2:4, 1, 0] = 255
    s_next = torch.zeros_like(s)
    s_next[0, 3:5, 2, 0] = 255  # the "ball" moved one pixel down and right
    delta = delta_target(s, s_next)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(150):
        _, predictions = model(s)
        loss, _ = min_loss(delta, predictions)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < 1e-3
    winner = predictions.detach()[0, min_loss(delta, predictions)[1][0]].view(1, 1, 8, 8)
    predicted_next = ((scale_frames(s) + winner).clamp(-1, 1) + 1) * 127.5
    predicted_next = predicted_next.permute(0, 2, 3, 1)  # back to channels last, 0..255
    assert (predicted_next - s_next.float()).abs().max() < 8  # loss 1e-3: a few grey levels
    assert torch.equal(predicted_next > 127.5, s_next > 127)


def test_losses_work_on_image_shapes(model: PixelLatentModel) -> None:
    s, s_next = frames(4), frames(4, seed=1)
    delta = delta_target(s, s_next)
    logits, predictions = model(s)
    total, winners, metrics = latent_losses(
        delta, logits, predictions, (torch.tensor([0, 1, 2, 0]), 0.5)
    )
    images = predictions.view(4, 3, 2, 16, 16)
    errors = (images - delta.view(4, 1, 2, 16, 16)).pow(2).sum(dim=(2, 3, 4))
    assert torch.equal(winners, errors.argmin(dim=1))
    assert metrics.loss_min == pytest.approx(errors.min(dim=1).values.mean().item(), rel=1e-5)
    total.backward()
    assert all(p.grad is not None for p in model.decoder.parameters())
    dyn, _ = pretrain_loss(
        delta, predictions.detach(), torch.tensor([2, 1, 0, 0]), logits.softmax(1)
    )
    assert dyn.item() == pytest.approx(
        errors[torch.arange(4), torch.tensor([2, 1, 0, 0])].mean().item(), rel=1e-5
    )


def test_zstar_is_taken_in_code_space(model: PixelLatentModel) -> None:
    s = frames(3)
    with torch.no_grad():
        predicted = (
            scale_frames(s)[:, None] + model.predict_deltas(model.encode_features(s))
        ).clamp(-1, 1)
        # The next observation (raw scale, channels last) that latent 1 predicts.
        s_next = ((predicted[:, 1] + 1) * 127.5).permute(0, 2, 3, 1)
        errors = latent_errors(model, s, s_next)
    assert errors[:, 1].abs().max() < 1e-6
    assert torch.equal(errors.argmin(dim=1), torch.ones(3, dtype=torch.int64))


def test_vector_latent_errors_match_state_space_errors() -> None:
    torch.manual_seed(0)
    vector = LatentModel(6, 4)
    s, s_next = torch.randn(5, 6), torch.randn(5, 6)
    with torch.no_grad():
        expected = (s_next - s - vector.predict_deltas(vector.encode(s)).transpose(0, 1)).transpose(
            0, 1
        )
        torch.testing.assert_close(latent_errors(vector, s, s_next), expected.pow(2).sum(2))


def test_batches_keep_uint8_frames_and_scale_each_batch() -> None:
    s, s_next = frames(10).numpy(), frames(10, seed=1).numpy()
    batches = PixelBatches(s, s_next)
    assert batches.states.dtype == torch.uint8 and len(batches) == 10
    assert batches.states.data_ptr() == s.ctypes.data  # no copy of the frames on the CPU
    idx = torch.tensor([3, 7])
    states, delta = batches.batch(idx)
    assert torch.equal(states, torch.from_numpy(s[[3, 7]]))
    torch.testing.assert_close(delta, delta_target(states, torch.from_numpy(s_next[[3, 7]])))
    with pytest.raises(ValueError, match="uint8"):
        PixelBatches(s.astype(np.float32), s_next)
    assert isinstance(transition_batches(s, s_next), PixelBatches)
    vec = transition_batches(np.ones((4, 6), np.float32), np.full((4, 6), 3, np.float32))
    states, delta = vec.batch(torch.tensor([1, 2]))
    assert torch.equal(states, torch.ones(2, 6)) and torch.equal(delta, torch.full((2, 6), 2.0))


# ------------------------------------------------------------------------- choosing, errors


def test_factory_chooses_by_observation_rank() -> None:
    assert isinstance(make_latent_model((6,), 3), LatentModel)
    assert isinstance(make_latent_model(SHAPE, 3), PixelLatentModel)
    assert isinstance(make_action_remapper(SHAPE, 3, 2), PixelActionRemapper)
    with pytest.raises(ValueError, match="neither vectors"):
        make_latent_model((4, 4), 3)


def test_bad_inputs_get_clear_messages(model: PixelLatentModel) -> None:
    with pytest.raises(ValueError, match="stack of 2 frame"):
        model(frames(2, (16, 16, 1)))
    with pytest.raises(ValueError, match="channels last"):
        model(frames(2, (2, 16, 16)))
    with pytest.raises(ValueError, match="frame stacks do not match"):
        check_model_fits(model, (16, 16, 3), "ilpo/PongPixels-v0")
    with pytest.raises(ValueError, match="cannot take the vector observations"):
        check_model_fits(model, (6,))
    with pytest.raises(ValueError, match="vector LatentModel cannot take the image"):
        check_model_fits(LatentModel(6, 3), (64, 64, 2), "ilpo/PongPixels-v0")
    with pytest.raises(ValueError, match="not images"):
        PixelLatentModel((6,), 3)
    check_model_fits(model, SHAPE)
    check_model_fits(LatentModel(6, 3), (6,))


# ----------------------------------------------------------------------------- the renderer


def expected_pixel(v: float) -> float:
    """Where a coordinate in [-1, 1] lies on the 64-pixel grid (+1 is row/column 0)."""
    return (1.0 - v) / 2.0 * (pong.IMAGE_SIZE - 1)


def decode_frame(img: np.ndarray) -> dict[str, tuple[float, float]]:
    """Centres (row, col) of the left paddle, the right paddle and the ball in a frame."""
    on = img[..., 0] > 0
    cols = np.flatnonzero(on.any(axis=0))
    out: dict[str, tuple[float, float]] = {}
    # Paddles are 2 columns wide at columns 2-3 and 59-60; the ball (|x| <= 0.8) is in 5..58.
    left, right = on[:, :5], on[:, 58:]
    for name, part, offset in (("own", left, 0), ("opp", right, 58)):
        rows_on = np.flatnonzero(part.sum(axis=1) >= 2)  # a paddle row fills both columns
        out[name] = (rows_on.mean(), np.flatnonzero(part.any(axis=0)).mean() + offset)
    ball = on.copy()
    ball[:, :5] = ball[:, 58:] = False
    rows, bcols = np.nonzero(ball)
    if rows.size:
        out["ball"] = (rows.mean(), bcols.mean())
    assert cols.size > 0
    return out


def test_rendered_frames_put_ball_and_paddles_where_the_state_says() -> None:
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(300):
        own, opp = rng.uniform(-0.8, 0.8, 2)
        bx, by = rng.uniform(-0.8, 0.8), rng.uniform(-1, 1)
        vec = np.array([own, opp, bx, by, bx, by], dtype=np.float32)
        img = pong.render_state(vec)
        assert img.shape == (64, 64, 1) and img.dtype == np.uint8
        found = decode_frame(img)
        # A paddle is centred on its y; its 2 columns straddle x = -+0.9.
        for name, y, x in (("own", own, -pong.PADDLE_X), ("opp", opp, pong.PADDLE_X)):
            row, col = found[name]
            assert abs(row - expected_pixel(y)) <= 1.0
            assert abs(col - expected_pixel(-x)) <= 1.0
        row, col = found["ball"]  # the 2x2 ball, centred on (y, x)
        assert abs(row - expected_pixel(by)) <= 1.0 and abs(col - expected_pixel(-bx)) <= 1.0
        checked += 1
    assert checked == 300


def test_pixel_pong_shows_the_vector_games_frames_previous_first() -> None:
    vec_env, pix_env = make_env("ilpo/Pong-v0"), make_env("ilpo/PongPixels-v0")
    v, _ = vec_env.reset(seed=4)
    p, _ = pix_env.reset(seed=4)
    assert p.shape == (64, 64, 2) and p.dtype == np.uint8
    assert np.array_equal(p[..., :1], pong.render_state(v)) and np.array_equal(
        p[..., 1:], p[..., :1]
    )
    rng = np.random.default_rng(1)
    for _ in range(60):
        action = int(rng.integers(3))
        v_next, _, done, _, _ = vec_env.step(action)
        p_next, _, p_done, _, _ = pix_env.step(action)
        assert done == p_done
        assert np.array_equal(p_next[..., 0:1], pong.render_state(v))  # the previous frame
        assert np.array_equal(p_next[..., 1:2], pong.render_state(v_next))
        v = v_next
        if done:
            break


# ---------------------------------------------------------------------------- pixel datasets


@pytest.fixture(scope="module")
def vector_pong() -> Dataset:
    return record_dataset(DatasetConfig(env="ilpo/Pong-v0", size=400, seed=3))


def test_stack_indices_repeat_the_first_frame_of_each_episode() -> None:
    idx = stack_indices(np.array([0, 0, 0, 1, 1]), 3)
    assert idx.tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [3, 3, 3], [3, 3, 4]]


def test_a_pixel_dataset_is_the_vector_recording_as_the_pixel_env_shows_it(
    vector_pong: Dataset,
) -> None:
    pix = render_pixel_dataset(vector_pong)
    tr, vt = pix.transitions, vector_pong.transitions
    assert tr.states.shape == (400, 64, 64, 2) and tr.states.dtype == np.uint8
    assert pix.metadata.env_id == "ilpo/PongPixels-v0" and pix.metadata.frame_stack == 2
    assert np.array_equal(pix.actions, vector_pong.actions)
    assert np.array_equal(tr.episodes, vt.episodes)
    assert np.array_equal(pix.vector_states, vt.states)
    # Replaying the recorded actions in the pixel env (same reset seeds) shows these frames.
    env = make_env("ilpo/PongPixels-v0")
    first = 0
    for episode in np.unique(tr.episodes)[:2]:
        rows = np.flatnonzero(tr.episodes == episode)
        obs, _ = env.reset(seed=3 * 100_003 + int(episode))
        for i in rows:
            assert np.array_equal(obs, tr.states[i])
            obs, *_ = env.step(int(pix.actions[i]))
            assert np.array_equal(obs, tr.next_states[i])
        first += len(rows)
    assert first > 0


def test_pixel_datasets_round_trip_and_bad_ones_are_refused(
    vector_pong: Dataset, tmp_path: Path
) -> None:
    pix = render_pixel_dataset(vector_pong)
    path = save_dataset(pix, tmp_path / "pix.npz")
    loaded = load_dataset(path, env_id="ilpo/PongPixels-v0")
    assert loaded.transitions.states.dtype == np.uint8
    assert np.array_equal(loaded.transitions.next_states, pix.transitions.next_states)
    assert np.array_equal(loaded.vector_next_states, pix.vector_next_states)
    assert loaded.metadata.frame_stack == 2

    single = save_dataset(render_pixel_dataset(vector_pong, frame_stack=1), tmp_path / "one.npz")
    with pytest.raises(DatasetError, match="frame_stack=2"):
        load_dataset(single, env_id="ilpo/PongPixels-v0")
    with np.load(path) as npz:
        arrays = dict(npz)
    floats = {**arrays, "states": arrays["states"].astype(np.float32)}
    floats["next_states"] = arrays["next_states"].astype(np.float32)
    np.savez(tmp_path / "float.npz", **floats)
    with pytest.raises(DatasetError, match="uint8"):
        load_dataset(tmp_path / "float.npz", env_id="ilpo/PongPixels-v0")
    # The upload path validates from the .npy headers with the same rules.
    assert inspect_dataset(path, env_id="ilpo/PongPixels-v0").frame_stack == 2
    with pytest.raises(DatasetError, match="uint8"):
        inspect_dataset(tmp_path / "float.npz", env_id="ilpo/PongPixels-v0")
    with pytest.raises(DatasetError, match="frame_stack=2"):
        inspect_dataset(single, env_id="ilpo/PongPixels-v0")
    vec_path = save_dataset(vector_pong, tmp_path / "vec.npz")
    with pytest.raises(DatasetError, match="not images"):
        load_dataset(vec_path, env_id="ilpo/PongPixels-v0")
    np.savez(tmp_path / "half.npz", **{**arrays, "vector_states": arrays["vector_states"][:5]})
    with pytest.raises(DatasetError, match="vector_states"):
        load_dataset(tmp_path / "half.npz")


# ------------------------------------------------------------------------------ pixel prior


def test_the_reduction_is_a_pca_of_the_pooled_delta_images(vector_pong: Dataset) -> None:
    tr = render_pixel_dataset(vector_pong).transitions
    points, reduction = reduce_transitions(tr)
    assert points.shape == (400, PCA_COMPONENTS)
    pooled = (pool_frames(tr.next_states) - pool_frames(tr.states)).astype(np.float64)
    assert pooled.shape == (400, 16 * 16 * 2)
    reference = pooled.reshape(400, 16, 16, 2)  # mean pooling in the [-2, 2] delta scale
    raw = tr.next_states.astype(np.float64) / 127.5 - tr.states.astype(np.float64) / 127.5
    np.testing.assert_allclose(
        reference, raw.reshape(400, 16, 4, 16, 4, 2).mean(axis=(2, 4)), atol=1e-5
    )
    centred = pooled - pooled.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    k = 10  # leading components are well separated; compare them up to sign
    np.testing.assert_allclose(np.abs(points[:, :k]), np.abs(centred @ vt[:k].T), atol=1e-6)
    assert reduction.explained_variance_ratio == pytest.approx(
        (sv[:PCA_COMPONENTS] ** 2).sum() / (sv**2).sum(), rel=1e-6
    )
    assert np.array_equal(prior_points(vector_pong.transitions), vector_pong.transitions.deltas)
    np.testing.assert_array_equal(prior_points(tr), points)


def test_analysis_of_a_pixel_dataset(vector_pong: Dataset) -> None:
    from ilpo.diagnostics.selection import AnalysisConfig, analyze_dataset

    pix = render_pixel_dataset(vector_pong)
    config = AnalysisConfig(k_max=6, heatmap_samples=20, pca_samples=50)
    result = analyze_dataset(pix, config)
    assert result["dataset"]["obs_shape"] == [64, 64, 2]
    assert 2 <= result["selection"]["chosen_k"] <= 6
    assert any("4x4 mean pooling" in note for note in result["notes"])
    assert len(result["figures"]["distance_matrices"]["states"]) == 20
    vec = analyze_dataset(pix, config.model_copy(update={"pixel_points": "vector"}))
    direct = analyze_dataset(vector_pong, config)
    assert vec["selection"]["transitions_vs_clusters"] == pytest.approx(
        direct["selection"]["transitions_vs_clusters"]
    )
    with pytest.raises(ValueError, match="vector_states"):
        analyze_dataset(
            Dataset(pix.transitions, pix.metadata),
            config.model_copy(update={"pixel_points": "vector"}),
        )

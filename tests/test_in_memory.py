"""Training from memory serves the streaming path's samples, augmented with the same rates and semantics."""

import errno
import os

import pytest
import torch

from fusionnav.data import in_memory
from fusionnav.data.dataset import FrameDataset
from fusionnav.data.in_memory import EpochBatches, PreprocessedFrames, preprocessed_nbytes
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.data.transforms import InputConfig
from fusionnav.errors import UserError
from fusionnav.train.loop import holds_in_memory, make_loader


@pytest.fixture(scope="module")
def camera_sized_data(tmp_path_factory):
    """Frames at 90x160, so that preprocessing to 45x80 resizes them as a recording's would be."""
    return write_synthetic_dataset(
        tmp_path_factory.mktemp("camera") / "data", episodes=3, frames_per_episode=30, height=90, width=160
    )


def _episode_names(root):
    return sorted(p.name for p in (root / "episodes").iterdir())


@pytest.mark.parametrize("modality", ["fused", "depth"])
def test_in_memory_samples_equal_the_streamed_samples_without_augmentation(camera_sized_data, modality):
    dataset = FrameDataset(camera_sized_data, _episode_names(camera_sized_data), InputConfig((45, 80)), modality)
    frames = PreprocessedFrames.from_dataset(dataset)
    assert len(frames) == len(dataset) == 90
    for index in range(len(dataset)):
        streamed, held = dataset[index], frames[index]
        assert all(torch.equal(a, b) for a, b in zip(streamed, held)), index
    in_order = [make_loader(dataset, 16, shuffle=False, num_workers=0, in_memory=memory) for memory in (False, True)]
    for streamed, held in zip(*in_order, strict=True):
        assert all(torch.equal(a, b) for a, b in zip(streamed, held))


def test_in_memory_augmentation_has_the_configured_rates_and_negates_exactly_the_mirrored_labels(camera_sized_data):
    dataset = FrameDataset(
        camera_sized_data,
        _episode_names(camera_sized_data),
        InputConfig((45, 80)),
        modality_dropout=0.3,
        mirror_probability=0.5,
    )
    frames = PreprocessedFrames.from_dataset(dataset)
    batches = EpochBatches(len(frames), 32, shuffle=True, seed=0, modality_dropout=0.3, mirror_probability=0.5)
    stored = frames.color, frames.depth, frames.angular_velocity_radps
    counts = {"samples": 0, "mirrored": 0, "dropped": 0, "color_zeroed": 0}
    for epoch in range(50):
        batches.set_epoch(epoch)
        for plan in batches:
            color, depth, angular_velocity = frames[plan]
            stored_color, stored_depth, stored_label = (t[plan.indices] for t in stored)
            flip = plan.mirrored[:, None, None, None]
            expected_color = (
                torch.where(flip, stored_color.flip(-1), stored_color) * ~plan.zero_color[:, None, None, None]
            )
            expected_depth = (
                torch.where(flip, stored_depth.flip(-1), stored_depth) * ~plan.zero_depth[:, None, None, None]
            )
            assert torch.equal(color, expected_color) and torch.equal(depth, expected_depth)
            assert torch.equal(angular_velocity[plan.mirrored], -stored_label[plan.mirrored])
            assert torch.equal(angular_velocity[~plan.mirrored], stored_label[~plan.mirrored])
            assert not (plan.zero_color & plan.zero_depth).any()
            counts["samples"] += len(plan.indices)
            counts["mirrored"] += int(plan.mirrored.sum())
            counts["dropped"] += int((plan.zero_color | plan.zero_depth).sum())
            counts["color_zeroed"] += int(plan.zero_color.sum())
    assert counts["samples"] == 50 * len(frames)
    assert counts["mirrored"] / counts["samples"] == pytest.approx(0.5, abs=0.03)
    assert counts["dropped"] / counts["samples"] == pytest.approx(0.3, abs=0.03)
    assert counts["color_zeroed"] / counts["dropped"] == pytest.approx(0.5, abs=0.05)


def test_an_epoch_visits_every_sample_once_in_an_order_set_by_seed_and_epoch():
    def order(seed, epoch):
        batches = EpochBatches(100, 32, shuffle=True, seed=seed)
        batches.set_epoch(epoch)
        return torch.cat([plan.indices for plan in batches])

    assert len(EpochBatches(100, 32, shuffle=True)) == 4
    assert sorted(order(0, 0).tolist()) == list(range(100))
    assert torch.equal(order(0, 3), order(0, 3))
    assert not torch.equal(order(0, 0), order(0, 1)) and not torch.equal(order(0, 0), order(1, 0))


def test_auto_holds_the_data_in_memory_when_it_takes_at_most_a_quarter_of_free_memory_and_4_gib(
    camera_sized_data, monkeypatch
):
    dataset = FrameDataset(camera_sized_data, _episode_names(camera_sized_data), InputConfig((45, 80)))
    nbytes = preprocessed_nbytes(dataset)
    assert nbytes == 90 * 4 * (4 * 45 * 80 + 1)
    monkeypatch.setattr(in_memory, "available_memory_bytes", lambda: 4 * nbytes)
    assert holds_in_memory("auto", [dataset]) and holds_in_memory("on", [dataset])
    assert not holds_in_memory("off", [dataset])
    monkeypatch.setattr(in_memory, "available_memory_bytes", lambda: 4 * nbytes - 4)
    assert not holds_in_memory("auto", [dataset]) and holds_in_memory("on", [dataset])
    monkeypatch.setattr(in_memory, "available_memory_bytes", lambda: 2**40)
    assert in_memory.fits_in_memory(4 * 2**30) and not in_memory.fits_in_memory(4 * 2**30 + 1)
    with pytest.raises(UserError, match="auto, on, off"):
        holds_in_memory("yes", [dataset])


@pytest.mark.parametrize("modality", ["fused", "color", "depth"])
def test_a_frame_cache_gives_the_preprocessed_frames_and_is_read_instead_of_preprocessing_again(
    camera_sized_data, tmp_path, monkeypatch, modality
):
    names = _episode_names(camera_sized_data)
    dataset = FrameDataset(camera_sized_data, names, InputConfig((45, 80)), modality)
    preprocessed = PreprocessedFrames.from_dataset(dataset)
    calls = []
    counted = in_memory.preprocess
    monkeypatch.setattr(in_memory, "preprocess", lambda *args, **kw: calls.append(1) or counted(*args, **kw))
    for expected_calls in (3, 3):  # one per episode of 30 frames while filling the cache, none when reading it
        cached = PreprocessedFrames.from_dataset(dataset, cache_dir=tmp_path)
        assert len(calls) == expected_calls
        assert torch.equal(cached.color, preprocessed.color) and torch.equal(cached.depth, preprocessed.depth)
        assert torch.equal(cached.angular_velocity_radps, preprocessed.angular_velocity_radps)
    assert len(list(tmp_path.glob("*.npy"))) == 3 and not list(tmp_path.glob("*.tmp"))


def test_a_frame_cache_preprocesses_anew_for_another_input_or_a_changed_episode_and_shares_hard_links(
    camera_sized_data, tmp_path
):
    names = _episode_names(camera_sized_data)
    episode = FrameDataset(camera_sized_data, names, InputConfig((45, 80))).episodes()[0]
    first = in_memory.cache_file(episode, InputConfig((45, 80)), tmp_path)
    assert in_memory.cache_file(episode, InputConfig((45, 80)), tmp_path) == first
    assert in_memory.cache_file(episode, InputConfig((36, 64)), tmp_path) != first
    assert in_memory.cache_file(episode, InputConfig((45, 80), depth_encoding="nearness"), tmp_path) != first
    linked = tmp_path / "linked" / episode.name  # hard links, as the DAgger stage's aggregated data set makes
    linked.mkdir(parents=True)
    for f in episode.path.iterdir():
        os.link(f, linked / f.name)
    assert in_memory.cache_file(in_memory.Episode(linked), InputConfig((45, 80)), tmp_path) == first
    labels = episode.path / "frames.csv"
    stat = labels.stat()
    os.utime(labels, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))  # re-recorded: another stamp
    assert in_memory.cache_file(episode, InputConfig((45, 80)), tmp_path) != first


def test_a_damaged_cached_file_is_preprocessed_again(camera_sized_data, tmp_path):
    dataset = FrameDataset(camera_sized_data, _episode_names(camera_sized_data), InputConfig((45, 80)))
    expected = PreprocessedFrames.from_dataset(dataset, cache_dir=tmp_path)
    damaged = sorted(tmp_path.glob("*.npy"))[0]
    damaged.write_bytes(damaged.read_bytes()[:1000])  # cut short, as a full disk would leave it
    again = PreprocessedFrames.from_dataset(dataset, cache_dir=tmp_path)
    assert torch.equal(again.color, expected.color) and torch.equal(again.depth, expected.depth)
    assert damaged.stat().st_size > 1000


def test_a_frame_cache_that_cannot_be_written_warns_once_and_training_gets_its_frames(
    camera_sized_data, tmp_path, monkeypatch, caplog
):
    dataset = FrameDataset(camera_sized_data, _episode_names(camera_sized_data), InputConfig((45, 80)))
    expected = PreprocessedFrames.from_dataset(dataset)

    writes = []

    def disk_full(out, frames):
        writes.append(1)
        out.write(b"\x93NUMPY")  # a few bytes in, as a full disk stops a write
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(in_memory.np, "save", disk_full)
    with caplog.at_level("WARNING"):
        frames = PreprocessedFrames.from_dataset(dataset, cache_dir=tmp_path / "cache")
    assert torch.equal(frames.color, expected.color) and torch.equal(frames.depth, expected.depth)
    warnings = [r.getMessage() for r in caplog.records if "frame cache" in r.getMessage()]
    assert len(warnings) == 1 and "No space left on device" in warnings[0] and "goes on without it" in warnings[0]
    assert len(writes) == 1  # the other two episodes do not try the full disk again
    assert not list((tmp_path / "cache").iterdir())  # no cut-short file to be mistaken for a cached one
    not_a_directory = tmp_path / "file"
    not_a_directory.write_text("")
    again = PreprocessedFrames.from_dataset(dataset, cache_dir=not_a_directory)
    assert torch.equal(again.depth, expected.depth)


def test_color_jitter_scales_only_color_within_its_bounds_in_memory_and_streamed(camera_sized_data):
    strength = 0.4
    names = _episode_names(camera_sized_data)
    plain = PreprocessedFrames.from_dataset(FrameDataset(camera_sized_data, names, InputConfig((45, 80))))
    batches = EpochBatches(len(plain), 32, shuffle=True, seed=5, modality_dropout=0.5, color_jitter=strength)
    gains = []
    for plan in batches:
        color, depth, angular_velocity = plain[plan]
        stored_color = plain.color[plan.indices] * ~plan.zero_color[:, None, None, None]
        expected = (stored_color * plan.color_gains[:, :, None, None]).clamp(0, 1)
        assert torch.allclose(color, expected)
        assert torch.equal(depth, plain.depth[plan.indices] * ~plan.zero_depth[:, None, None, None])
        assert torch.equal(angular_velocity, plain.angular_velocity_radps[plan.indices])
        assert (color[plan.zero_color] == 0).all()
        gains.append(plan.color_gains)
    gains = torch.cat(gains)
    low, high = (1 - strength) * (1 - strength / 2), (1 + strength) * (1 + strength / 2)
    assert gains.shape == (len(plain), 3) and low <= gains.min() and gains.max() <= high
    assert gains.std(0).min() > 0.1 and (gains[:, 0] != gains[:, 1]).all()  # a white balance per sample
    without = EpochBatches(len(plain), 32, shuffle=True, seed=5, modality_dropout=0.5)
    assert all(p.color_gains is None for p in without)

    streamed = FrameDataset(camera_sized_data, names, InputConfig((45, 80)), color_jitter=strength)
    torch.manual_seed(0)
    for index in (0, 17, 89):
        color, depth, _ = streamed[index]
        reference = plain[index][0]
        ratio = color[reference > 0.05] / reference[reference > 0.05]
        assert not torch.allclose(color, reference) and low - 1e-6 <= ratio.min() and ratio.max() <= high + 1e-6
        assert torch.equal(depth, plain[index][1])


def test_color_jitter_in_memory_is_reproducible_from_the_seed(camera_sized_data):
    dataset = FrameDataset(
        camera_sized_data, _episode_names(camera_sized_data), InputConfig((45, 80)), color_jitter=0.3
    )

    def first_batch(seed):
        return next(iter(make_loader(dataset, 16, shuffle=True, num_workers=0, seed=seed, in_memory=True)))[0]

    assert torch.equal(first_batch(2), first_batch(2)) and not torch.equal(first_batch(2), first_batch(3))


def test_color_shuffle_reorders_only_color_channels_in_memory_and_streamed(camera_sized_data):
    names = _episode_names(camera_sized_data)
    plain = PreprocessedFrames.from_dataset(FrameDataset(camera_sized_data, names, InputConfig((45, 80))))
    batches = EpochBatches(len(plain), 32, shuffle=True, seed=5, mirror_probability=0.5, color_shuffle=0.5)
    orders = []
    for plan in batches:
        color, depth, _ = plain[plan]
        stored = plain.color[plan.indices]
        mirrored = plan.mirrored[:, None, None, None]
        stored = torch.where(mirrored, stored.flip(-1), stored)
        expected = torch.stack([image[order] for image, order in zip(stored, plan.color_orders)])
        assert torch.equal(color, expected) and plan.color_gains is None
        assert torch.equal(depth, torch.where(mirrored, plain.depth[plan.indices].flip(-1), plain.depth[plan.indices]))
        orders.append(plan.color_orders)
    orders = torch.cat(orders)
    assert (orders.sort(dim=1).values == torch.arange(3)).all()  # permutations of R, G, B
    reordered = (orders != torch.arange(3)).any(dim=1).float().mean()
    assert 0.3 < reordered < 0.55  # half the samples drawn, 5 in 6 of them not the identity
    assert len({tuple(o) for o in orders.tolist()}) == 6
    assert all(p.color_orders is None for p in EpochBatches(len(plain), 32, shuffle=True, seed=5))

    streamed = FrameDataset(camera_sized_data, names, InputConfig((45, 80)), color_shuffle=1.0)
    torch.manual_seed(1)
    seen = set()
    for index in range(12):
        color, depth, _ = streamed[index]
        reference = plain[index][0]
        order = [next(k for k in range(3) if torch.equal(color[c], reference[k])) for c in range(3)]
        seen.add(tuple(order))
        assert torch.equal(depth, plain[index][1])
    assert len(seen) > 1

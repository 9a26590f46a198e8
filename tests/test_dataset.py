"""PyTorch datasets over built shards: tensors, ids, pairs, ranks x workers, resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from nova_data import ShardDataset, ShardIterableDataset, collate
from nova_data.errors import ShardError


def test_map_style_gives_model_ready_tensors(built_dataset):
    ds = ShardDataset(built_dataset)
    assert len(ds) == 21
    sample = ds[5]
    assert sample["image"].shape == (3, 64, 64) and sample["image"].dtype == torch.uint8
    assert sample["map"].shape == (8, 64, 64) and sample["map"].dtype == torch.bool
    assert sample["depth_tokens"].shape == (16, 16) and sample["goal_ids"].dtype == torch.int64
    assert sample["action"].shape == (2,) and sample["future"].shape == (8, 3)
    assert ds.by_id(sample["record_id"])["record_id"] == sample["record_id"]
    batch = collate([ds[0], ds[1], ds[2]])
    assert batch["image"].shape == (3, 3, 64, 64) and len(batch["record_id"]) == 3


def test_column_projection_and_pairs(built_dataset):
    ds = ShardDataset(
        built_dataset, columns=["goal_token_ids", "steer_rad", "speed_norm"], pairs=True
    )
    prev, cur = ds[4]
    assert set(cur) == {"record_id", "goal_ids", "action"}
    idx = int(cur["record_id"][-6:])
    assert int(prev["record_id"][-6:]) == max(idx - 1, 0)
    raw = ShardDataset(built_dataset, columns=["record_id"], transform=None)[0]
    assert set(raw) == {"record_id", "prev_record_id"}


def _record_id(record):
    return record["record_id"]


def _epoch(root, rank, world, workers, epoch=0, state=None, batch=2):
    ds = ShardIterableDataset(root, columns=["record_id"], seed=7, rank=rank, world_size=world,
                              batch_size=batch, transform=_record_id)  # fmt: skip
    ds.set_epoch(epoch)
    if state:
        ds.load_state_dict(state)
    loader = DataLoader(ds, batch_size=batch, num_workers=workers, collate_fn=list,
                        multiprocessing_context="spawn" if workers else None)  # fmt: skip
    return [rid for b in loader for rid in b]


def test_two_ranks_two_workers_see_every_record_once_per_epoch(built_dataset):
    seen = _epoch(built_dataset, 0, 2, 2) + _epoch(built_dataset, 1, 2, 2)
    assert len(seen) == 21 and len(set(seen)) == 21
    assert _epoch(built_dataset, 0, 2, 2) == _epoch(
        built_dataset, 0, 2, 0
    )  # workers keep the order
    assert _epoch(built_dataset, 0, 1, 0, epoch=1) != _epoch(built_dataset, 0, 1, 0, epoch=0)


def test_resume_mid_epoch_continues_with_the_remaining_records(built_dataset):
    full = _epoch(built_dataset, 0, 1, 0, epoch=3)
    ds = ShardIterableDataset(built_dataset, seed=7, batch_size=2)
    ds.set_epoch(3)
    state = ds.state_dict(samples_seen=8)
    rest = _epoch(built_dataset, 0, 1, 2, state=state)
    assert rest == full[8:]


def test_random_access_decodes_the_same_record_as_sequential_reading(built_dataset):
    # A row asked first of a freshly read row group is decoded alone; the next row of the
    # group decodes it whole. Both paths must give identical records, whatever the order.
    import random

    sequential = ShardDataset(built_dataset, transform=None)
    reference = [sequential[i] for i in range(len(sequential))]
    shuffled = ShardDataset(built_dataset, transform=None)
    for i in random.Random(0).sample(range(len(shuffled)), len(shuffled)):
        shuffled.shards._cache.clear()  # every access a fresh row group: one-row decode
        got = shuffled[i]
        assert got.keys() == reference[i].keys()
        for key, value in got.items():
            want = reference[i][key]
            same = np.array_equal(value, want) if isinstance(value, np.ndarray) else value == want
            assert same, (i, key)
    image = ShardDataset(built_dataset)[3]["image"]
    assert image.shape[0] == 3 and image.dtype == torch.uint8


def _copy(built_dataset, dst):
    import shutil

    shutil.copytree(built_dataset, dst, ignore=shutil.ignore_patterns("_source"))
    return dst


def test_several_folders_read_as_one_with_ids_scoped_to_their_folder(built_dataset, tmp_path):
    """Two towns name their logs alike: a copy of the dataset has every record id again."""
    other = _copy(built_dataset, tmp_path / "other")
    one = ShardDataset(built_dataset, pairs=True)
    both = ShardDataset([built_dataset, other], pairs=True)
    assert len(both) == 2 * len(one) == 42
    rid = one[4][1]["record_id"]
    assert both.index_of(rid, folder=0) == one.index_of(rid)
    assert both.index_of(rid, folder=1) == len(one) + one.index_of(rid)
    with pytest.raises(KeyError, match="more than one dataset folder"):
        both.index_of(rid)
    # A pair's previous frame is looked up in its own folder (unscoped, the id is ambiguous).
    prev, cur = both[len(one) + 4]
    assert torch.equal(prev["image"], one[4][0]["image"]) and cur["record_id"] == rid
    stream = ShardIterableDataset([built_dataset, other], columns=["record_id"], shuffle=False,
                                  transform=_record_id)  # fmt: skip
    assert list(stream) == [one[i][1]["record_id"] for i in range(len(one))] * 2


def test_folders_built_with_other_record_settings_are_refused(built_dataset, tmp_path):
    other = _copy(built_dataset, tmp_path / "other")
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["config"]["record"]["jpeg_quality"] = 75
    (other / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ShardError, match=r"other: record settings \['jpeg_quality'\] differ"):
        ShardDataset([built_dataset, other])


def test_an_unknown_id_names_every_folder_searched(built_dataset, tmp_path):
    other = _copy(built_dataset, tmp_path / "other")
    with pytest.raises(KeyError, match=f"in {built_dataset}, {other}"):
        ShardDataset([built_dataset, other]).index_of("no-such-record")


class _Worker:
    def __init__(self, wid, n):
        self.id, self.num_workers = wid, n


def _rank_stream(ds, workers, monkeypatch):
    """The records a DataLoader with ``workers`` workers yields from ``ds``, in its order:
    batch i comes from worker i % workers (skipping exhausted ones), as torch does."""
    import nova_data.reading.dataset as dataset_mod

    iters = []
    for w in range(workers):
        monkeypatch.setattr(dataset_mod, "get_worker_info", lambda w=w: _Worker(w, workers))
        items = list(iter(ds))
        iters.append([items[i : i + ds.batch_size] for i in range(0, len(items), ds.batch_size)])
    monkeypatch.setattr(dataset_mod, "get_worker_info", lambda: None)
    out, i = [], 0
    while any(iters):
        if iters[i % workers]:
            out.extend(iters[i % workers].pop(0))
        i += 1
    return out


@pytest.mark.parametrize("n_ranks", [1, 2, 3])
@pytest.mark.parametrize("n_workers", [1, 2, 3])
def test_a_state_resumes_exactly_on_other_ranks_and_workers(built_dataset, monkeypatch, n_ranks,
                                                            n_workers):  # fmt: skip
    def stream(rank, world, workers, state=None):
        ds = ShardIterableDataset(built_dataset, columns=["record_id"], seed=5, rank=rank,
                                  world_size=world, batch_size=2, transform=_record_id)  # fmt: skip
        ds.set_epoch(2)
        if state is not None:
            ds.load_state_dict(state)
        return ds, _rank_stream(ds, workers, monkeypatch)

    order = stream(0, 1, 1)[1]  # the epoch's order: seed and epoch alone
    assert len(order) == len(set(order)) == 21
    seen_per_rank = 4  # two batches of 2 on every rank, then a checkpoint
    first, states = [], []
    for rank in range(n_ranks):
        ds, records = stream(rank, n_ranks, n_workers)
        assert records == order[rank::n_ranks]  # workers keep the rank's order
        first += records[:seen_per_rank]
        states.append(ds.state_dict(samples_seen=seen_per_rank))
    assert sorted(first) == sorted(order[: n_ranks * seen_per_rank])
    assert all(s == states[0] | {"world_size": n_ranks} for s in states)
    for m_ranks in (1, 2, 3):
        for v_workers in (1, 2, 3):
            rest = []
            for rank in range(m_ranks):
                ds, records = stream(rank, m_ranks, v_workers, states[rank % n_ranks])
                rest += records
            assert sorted(first + rest) == sorted(order), (m_ranks, v_workers)
            assert sorted(rest) == sorted(order[n_ranks * seen_per_rank :])
            # A second checkpoint of the resumed run counts on from the first one.
            again = ds.state_dict(samples_seen=1)
            assert again["consumed"] == n_ranks * seen_per_rank + m_ranks


@pytest.mark.slow
def test_elastic_resume_through_real_dataloader_workers(built_dataset):
    full = _epoch(built_dataset, 0, 1, 0, epoch=4)
    ds = ShardIterableDataset(built_dataset, seed=7, rank=1, world_size=2, batch_size=2)
    ds.set_epoch(4)
    state = ds.state_dict(samples_seen=4)  # 2 ranks x 4 records: the first 8 of the epoch
    rest = _epoch(built_dataset, 0, 3, 2, state=state) + _epoch(built_dataset, 1, 3, 2, state=state)
    rest += _epoch(built_dataset, 2, 3, 2, state=state)
    assert sorted(rest) == sorted(full[8:])


def test_a_state_from_before_elastic_resume_skips_the_ranks_own_stream(built_dataset):
    full = _epoch(built_dataset, 0, 1, 0, epoch=3)
    legacy = {"epoch": 3, "samples_seen": 5, "seed": 7}
    assert _epoch(built_dataset, 0, 1, 0, state=legacy) == full[5:]


@pytest.fixture(scope="module")
def second_dataset(nuscenes_root, small_record_config, tmp_path_factory):
    """Another folder of the same kind of records (one 5 s scene: 11 records)."""
    from nova_data.build import BuildConfig, build_shards

    out = tmp_path_factory.mktemp("mix") / "ds"
    cfg = BuildConfig(
        out=out, source="nuscenes", root=nuscenes_root, record=small_record_config,
        split_by="log-hash", val_fraction=0.0, row_group_size=4,
    )  # fmt: skip
    assert not build_shards(cfg).errors
    return out


def _tagged(tag, record):
    return tag, record["record_id"]


def _source(root, tag="a", seed=1):
    """Samples (tag, record id): two towns of one seed share record ids."""
    import functools

    return ShardIterableDataset(
        root, columns=["record_id"], seed=seed, transform=functools.partial(_tagged, tag)
    )


def test_a_mixture_keeps_its_proportions_and_each_record_once(built_dataset, second_dataset):
    from nova_data import ShardMixture

    a, b = _source(built_dataset, "a"), _source(second_dataset, "b")
    mix = ShardMixture([a, b], weights=[3, 1], seed=4)
    # The most 3:1 allows without repeating: b's 11 records give 44 samples, but a has 21.
    assert len(mix) == 28
    seen = list(mix)
    assert len(seen) == len(set(seen)) == 28 and sum(t == "a" for t, _ in seen) == 21
    assert list(ShardMixture([a, b], weights=[3, 1], seed=4)) == seen  # deterministic
    mix.set_epoch(1)
    again = list(mix)
    assert again != seen and len(set(again)) == 28 and sum(t == "a" for t, _ in again) == 21
    with pytest.raises(Exception, match="samples need 30 records of source 0"):
        ShardMixture([a, b], weights=[3, 1], samples=40)
    drawn = list(ShardMixture([a, b], weights=[1, 1], samples=400, replacement=True, seed=2))
    share_b = sum(t == "b" for t, _ in drawn) / len(drawn)
    assert len(drawn) == 400 and 0.4 < share_b < 0.6


def test_a_mixture_resumes_on_other_ranks_and_workers(built_dataset, second_dataset, monkeypatch):
    from nova_data import ShardMixture

    def mix(rank=0, world=1):
        srcs = [_source(built_dataset, "a"), _source(second_dataset, "b")]
        return ShardMixture(srcs, weights=[2, 1], seed=9, rank=rank, world_size=world,
                            batch_size=2)  # fmt: skip

    whole = list(mix())
    first, states = [], []
    for rank in range(2):
        m = mix(rank, 2)
        first += _rank_stream(m, 2, monkeypatch)[:6]
        states.append(m.state_dict(samples_seen=6))
    rest = []
    for rank in range(3):
        m = mix(rank, 3)
        m.load_state_dict(states[0])
        rest += _rank_stream(m, 1, monkeypatch)
    assert sorted(first) == sorted(whole[:12]) and sorted(first + rest) == sorted(whole)


def test_a_mixture_of_different_records_names_the_field(built_dataset, nuscenes_root, tmp_path):
    from nova_data import ShardMixture
    from nova_data.build import BuildConfig, build_shards
    from nova_data.records import RecordConfig

    out = tmp_path / "big"
    cfg = BuildConfig(out=out, source="nuscenes", root=nuscenes_root,
                      record=RecordConfig(image_size=(32, 32)), split_by="log-hash")  # fmt: skip
    assert not build_shards(cfg).errors
    with pytest.raises(ShardError, match=r"dims\.depth_height"):
        ShardMixture([_source(built_dataset), _source(out)], weights=[1, 1])


def test_mixture_draws_follow_the_weights_within_2_percent(built_dataset, second_dataset):
    from nova_data import ShardMixture

    srcs = [_source(built_dataset, "a"), _source(second_dataset, "b"), _source(built_dataset, "c")]
    for seed in (0, 1):
        mix = ShardMixture(srcs, weights=[0.5, 0.3, 0.2], samples=10_000, replacement=True,
                           seed=seed)  # fmt: skip
        picks = np.bincount([source for source, _ in mix.epoch_order()], minlength=3)
        assert np.all(np.abs(picks / 10_000 - [0.5, 0.3, 0.2]) <= 0.02), picks

import argparse
import json

import numpy as np

from lifelong_manip.recognition import (
    ColorShapeSizeExtractor,
    Recording,
    ablate,
    add_ablate_parser,
    load_recording,
    replay_sequence,
    save_recording,
)


def _synthetic(n_objects=3, per=4, views=3, d=16, seed=0, crops=False):
    rng = np.random.default_rng(seed)
    protos = rng.normal(size=(n_objects, d))
    labels = np.repeat(np.arange(n_objects), per)
    rng.shuffle(labels)

    def feats(n):
        f = protos[labels][:, None] + 0.01 * rng.normal(size=(len(labels), n, d))
        return (f / np.linalg.norm(f, axis=-1, keepdims=True)).astype(np.float32)

    return labels, feats(8), feats(views)


def test_replay_perfect_separation():
    labels, q, v = _synthetic()
    s = replay_sequence(q, v, labels, np.arange(len(labels)), k=4, delta=0.1)
    assert s.positives == len(labels) - 3
    assert s.true_positives == s.positives == s.answered
    assert s.precision == 1.0 and s.recall == 1.0 and s.n_records == 3


def test_replay_tiny_delta_stores_duplicates():
    labels, q, v = _synthetic()
    s = replay_sequence(q, v, labels, np.arange(len(labels)), k=4, delta=1e-9)
    assert s.answered == 0 and s.recall == 0.0 and s.precision == 1.0
    assert s.n_records == len(labels)


def test_recording_roundtrip_ablate_and_cli(tmp_path, capsys):
    labels, q, v = _synthetic()
    t = len(labels)
    rec = Recording(
        query_crops=np.ones((t, 8, 8, 3), np.uint8),
        view_crops=np.ones((t, 3, 8, 8, 3), np.uint8),
        labels=labels,
        object_names=("a", "b", "c"),
        task_index=np.arange(t),
        extractor=ColorShapeSizeExtractor().name,  # the stored features are used as they are
        query_features=q,
        view_features=v,
    )
    path = save_recording(tmp_path / "rec.npz", rec)
    back = load_recording(path)
    assert back.object_names == ("a", "b", "c") and back.extractor == ColorShapeSizeExtractor().name
    np.testing.assert_array_equal(back.view_features, v)
    out = ablate(path, shuffles=3, ks=(1, 4), deltas=(0.05, 0.1), delta=0.1)
    assert out["precision"] == 1.0 and out["recall"] == 1.0
    assert len(out["table2"]) == 4
    parser = argparse.ArgumentParser()
    add_ablate_parser(parser.add_subparsers())
    args = parser.parse_args(["ablate-recognition", str(path), "--shuffles", "2", "--ks", "2"])
    assert args.func(args) == 0
    assert json.loads(capsys.readouterr().out)["shuffles"] == 2

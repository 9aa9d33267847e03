"""The fuzzer's cases (tests/fuzz.py) without a network: every graph target has a seed, and what must be refused is."""

import numpy as np

from common import keys, messages
from common.messages import perception_pb2
from common.service import check_finite
from deploy import graph
from tests import fuzz

SHAPE = fuzz.WorldShape("dressing", 14, (-1.0,) * 14, (1.0,) * 14)


def _targets():
    seeds = fuzz.request_seeds(SHAPE)
    return seeds, fuzz.discover([(s, f"{s}-0") for s in graph.services()], seeds, keys.DEFAULT_NAMESPACE)


def test_every_queryable_and_subscribed_stream_of_the_graph_has_a_valid_seed():
    seeds, targets = _targets()
    for service, spec in graph.services().items():
        for q in spec["queryables"]:
            if q != keys.Topic.PING:
                check_finite(seeds[(service, q)])  # a new queryable needs its seed here
    puts = {t.topic: t for t in targets if t.kind == "put"}
    assert set(puts) == set(fuzz.STREAM_SEEDS)
    assert {r.name for r in puts[keys.Topic.CAMERA_DEPTH].receivers} == {"perception/perception-0", "logger/logger-0"}
    assert all(t.schema is not None for t in targets)


def test_cases_say_who_must_refuse_them():
    seeds, targets = _targets()
    maker = fuzz.CaseMaker(np.random.default_rng(0), seeds, fuzz.out_of_range(SHAPE), huge=0)
    features = next(t for t in targets if t.topic == keys.Topic.FEATURES)
    for label in ("encoding", "nan"):
        assert maker.make(features, label).reject == "all"
    shape = maker.make(features, "shape")
    assert shape.reject == "handler" and len(perception_pb2.ClothFeatures.FromString(shape.payload).esf) < 640
    wrong = maker.make(features, "schema")
    assert wrong.reject == "strict" and wrong.encoding != messages.encoding_of(perception_pb2.ClothFeatures)
    depth = next(t for t in targets if t.topic == keys.Topic.CAMERA_DEPTH)
    frame = maker.make(depth, "shape")
    assert frame.key == depth.key and [k.rsplit("/", 1)[-1] for k, _, _ in frame.before] == ["rgb", "info"]
    assert maker.make(depth, "valid").reject == ""
    huge = fuzz.CaseMaker(np.random.default_rng(0), seeds, {}, huge=1)
    cases = [huge.make(depth, "valid") for _ in range(500)]
    assert [len(c.payload) for c in cases if c.label == "huge"] == [fuzz.HUGE_BYTES]

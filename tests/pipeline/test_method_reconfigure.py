"""``Method.reconfigure`` and ``Method.operating_point``: options read again per config, over
the operating point a model carries, and the final threshold each method applies named with
its source (docs/serve.md, "Settings")."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pickpoint.errors import ConfigError
from pickpoint.pipeline import PerceptionConfig
from pickpoint.pipeline.methods import METHODS, Method
from pickpoint.pipeline.methods.ctd import CTD
from pickpoint.pipeline.methods.scm import SCM
from pickpoint.pipeline.methods.starbl import StarBL
from pickpoint.pipeline.methods.tmppd import TMPPD

TMPPD_NAMES = dict(enumerate(("tomato_stem", "stem", "tomato", "immature")))


def _model(task: str, method_options: dict | None = None):
    """A stand-in for an Ultralytics model whose YAML carries ``method_options``."""
    yaml = {} if method_options is None else {"method_options": dict(method_options)}
    return SimpleNamespace(model=SimpleNamespace(yaml=yaml), task=task)


class _Net:
    """Records the keyword arguments of the network call a method makes."""

    def predict(self, x, **kw):
        self.kw = kw
        return ["results"]


def test_threshold_options_are_named_per_method():
    assert Method.threshold_option is None
    assert {n: METHODS[n].threshold_option for n in ("starbl", "ctd", "tmppd", "scm")} == {
        "starbl": "min_score", "ctd": "min_score", "tmppd": "min_conf", "scm": "min_conf",
    }  # fmt: skip


def test_ctd_reconfigure_reads_the_options_again_over_the_carried_ones():
    m = CTD(PerceptionConfig(conf=0.4), {0: "ripe"})
    m.check_model(_model("detect", {"candidate_conf": 0.3, "min_score": 0.5}), "w.pt")
    assert (m.options.candidate_conf, m.options.min_score) == (0.3, 0.5)
    assert m.operating_point() == (0.5, "model")
    base = m.config
    override = PerceptionConfig(conf=0.7, method_options={"min_score": 0.2, "nms": "ciou"})
    m.reconfigure(override)
    assert m.config is override
    # the config's values win, the model's candidate_conf stays
    assert (m.options.min_score, m.options.nms, m.options.candidate_conf) == (0.2, "ciou", 0.3)
    assert m.operating_point() == (0.2, "method_options")
    m.reconfigure(base)  # the restore of a per-call swap
    assert (m.options.min_score, m.options.nms, m.options.candidate_conf) == (0.5, "cwd", 0.3)
    assert m.config is base and m.operating_point() == (0.5, "model")
    # an explicit null is "no override": conf applies
    assert m.operating_point(PerceptionConfig(conf=0.45, method_options={"min_score": None})) \
        == (0.45, "conf")  # fmt: skip


def test_ctd_without_an_operating_point_of_its_own_uses_conf():
    m = CTD(PerceptionConfig(conf=0.35), {0: "ripe"})
    m.check_model(_model("detect"), "w.pt")
    assert m.options.min_score is None and m.operating_point() == (0.35, "conf")
    m.reconfigure(PerceptionConfig(conf=0.35, method_options={"min_score": 0.6}))
    assert m.operating_point() == (0.6, "method_options")


def test_operating_point_of_another_config_changes_nothing():
    m = CTD(PerceptionConfig(conf=0.4), {0: "ripe"})
    m.check_model(_model("detect", {"min_score": 0.5}), "w.pt")
    before = (m.config, m.options)
    assert m.operating_point(PerceptionConfig(method_options={"min_score": 0.9})) == (
        0.9, "method_options")  # fmt: skip
    assert (m.config, m.options) == before


def test_refused_options_raise_the_constructors_messages_and_change_nothing():
    m = CTD(PerceptionConfig(), {0: "ripe"})
    m.check_model(_model("detect", {"min_score": 0.5}), "w.pt")
    before = (m.config, m.options)
    with pytest.raises(ConfigError, match=r"^ctd method option min_score: expected 0..1 or null, "
                       r"got 2$"):  # fmt: skip
        m.reconfigure(PerceptionConfig(method_options={"min_score": 2}))
    with pytest.raises(ConfigError, match=r"^unknown ctd method options bogus; known: .*min_score"):
        m.reconfigure(PerceptionConfig(method_options={"bogus": 1}))
    with pytest.raises(ConfigError, match=r"min_conf: expected \(0.0, 1.0\], got 0"):
        TMPPD(PerceptionConfig(), TMPPD_NAMES).reconfigure(
            PerceptionConfig(method_options={"min_conf": 0})
        )
    assert (m.config, m.options) == before


def test_tmppd_applies_the_threshold_operating_point_names():
    """The conf the network is run with is the first element of ``operating_point()``, in
    each of its three cases."""
    m, net = TMPPD(PerceptionConfig(conf=0.4), TMPPD_NAMES), _Net()
    m.check_model(_model("pose", {"min_conf": 0.25}), "tmppd.pt")
    x = np.zeros((4, 4, 3), np.uint8)
    base = m.config
    cases = [
        (base, (0.25, "model")),
        (PerceptionConfig(conf=0.4, method_options={"min_conf": 0.6}), (0.6, "method_options")),
        (base, (0.25, "model")),
    ]
    for cfg, want in cases:
        m.reconfigure(cfg)
        m.predict(net, x, 320)
        assert m.operating_point() == want and net.kw["conf"] == want[0]
        assert m.options.min_conf == want[0]
    plain = TMPPD(PerceptionConfig(conf=0.3), TMPPD_NAMES)
    plain.check_model(_model("pose"), "tmppd.pt")
    plain.predict(net, x, 320)
    assert plain.operating_point() == (0.3, "conf") and net.kw["conf"] == 0.3


def test_scm_reconfigure_moves_min_conf(recwarn):
    m, net = SCM(PerceptionConfig(conf=0.4, method_options={"branch_model": "off"}),
                 {0: "lychee"}), _Net()  # fmt: skip
    m.check_model(_model("detect", {"min_conf": 0.3}), "scm.pt")
    assert m.operating_point() == (0.3, "model")
    base = m.config
    m.reconfigure(PerceptionConfig(method_options={"branch_model": "off", "min_conf": 0.7}))
    assert m.options.min_conf == 0.7 and m.operating_point() == (0.7, "method_options")
    net.predict = lambda x, **kw: [SimpleNamespace(kw=kw)]
    pred = m.predict(net, np.zeros((8, 8, 3), np.uint8), 320)
    assert pred.results.kw["conf"] == 0.7
    m.reconfigure(base)
    assert m.options.min_conf == 0.3 and m.options.branch_model == "off"


def test_starbl_operating_point_follows_its_second_look():
    m = StarBL(PerceptionConfig(conf=0.4), {0: "pickable", 1: "non-pickable"})
    assert m.operating_point() == (0.4, "conf")  # the detector alone: conf, seed 000 §2.2
    base = m.config
    m.reconfigure(PerceptionConfig(conf=0.4, method_options={"min_score": 0.8}))
    assert m.operating_point() == (0.4, "conf")  # min_score is the second look's threshold
    # a hand-built loaded second look (what check_model sets from a checkpoint)
    look = SimpleNamespace(min_score=0.35, decision="merge")
    m.reconfigure(base)
    m.second_look = m._loaded_look = look
    assert m.operating_point() == (0.35, "model")
    m.reconfigure(PerceptionConfig(conf=0.4, method_options={"min_score": 0.8}))
    assert m.options.min_score == 0.8 and m.operating_point() == (0.8, "method_options")
    m.reconfigure(PerceptionConfig(conf=0.5, method_options={"second_look": False}))
    assert m.second_look is None and m.operating_point() == (0.5, "conf")
    assert m._detector_kwargs()["conf"] == 0.5  # the detector's gate is conf again
    m.reconfigure(base)
    assert m.second_look is look and m.operating_point() == (0.35, "model")
    assert m._detector_kwargs()["conf"] == m.options.candidate_conf
    assert m.operating_point(PerceptionConfig(method_options={"second_look": False})) == (
        0.4, "conf")  # fmt: skip
    assert m.second_look is look


def test_a_method_without_options_reconfigures_its_config_only():
    class Plain(Method):
        name = "test-plain"
        point_names = ("p",)
        primary_point = "p"

        def postprocess(self, pred):
            raise NotImplementedError

    m = Plain(PerceptionConfig(conf=0.4), {0: "pickable"})
    assert not hasattr(m, "options") and m.operating_point() == (0.4, "conf")
    cfg = PerceptionConfig(conf=0.6, method_options={"anything": 1})
    m.reconfigure(cfg)
    assert m.config is cfg and m.operating_point() == (0.6, "conf")

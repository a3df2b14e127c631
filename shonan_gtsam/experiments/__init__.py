"""The papers' experiments, kept out of the library proper: published values and protocols
(:mod:`.paper`), GTSAM's own Shonan averaging as the benchmarks run it (:mod:`.gtsam_peer`)
and the reproduction report of ``shonan bench paper`` (:mod:`.report`)."""

from . import gtsam_peer, paper, report  # noqa: E402,F401

"""export-vfm silences the exporter's known harmless messages, and only those."""

from __future__ import annotations

import logging
import warnings

import pytest

from superflow.pipeline.vfm.export import HARMLESS_LOGS, quiet_exporter

REGISTRY_LOGGER, TORCHVISION_NOTE = HARMLESS_LOGS[0]


def test_the_known_warnings_are_silenced_and_others_pass() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with quiet_exporter():
            warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated, use ... instead.", FutureWarning)
            warnings.warn("some other future change", FutureWarning)
            warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated", UserWarning)  # another category
        warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated", FutureWarning)  # outside: shown
    assert [(w.category, str(w.message)) for w in caught] == [
        (FutureWarning, "some other future change"),
        (UserWarning, "`isinstance(treespec, LeafSpec)` is deprecated"),
        (FutureWarning, "`isinstance(treespec, LeafSpec)` is deprecated"),
    ]


def test_the_torchvision_note_is_dropped_and_other_records_kept(caplog: pytest.LogCaptureFixture) -> None:
    log = logging.getLogger(REGISTRY_LOGGER)
    with caplog.at_level(logging.WARNING, logger=REGISTRY_LOGGER):
        with quiet_exporter():
            log.warning("%s%s", TORCHVISION_NOTE, "nms")
            log.warning("an op failed to register")
        log.warning("%s%s", TORCHVISION_NOTE, "roi_align")  # outside: kept
    assert [r.getMessage() for r in caplog.records] == ["an op failed to register", TORCHVISION_NOTE + "roi_align"]
    assert not log.filters

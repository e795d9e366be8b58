"""Request digests, bounded request text and the once-per-sample ledger (pure, no ROS)."""

from __future__ import annotations

import hashlib

import pytest

from quad_msgs_py import requests


def test_digest_is_the_sha256_prefix_a_user_computes_with_sha256sum() -> None:
    # printf '%s' 'name: well' | sha256sum | cut -c1-16
    full = hashlib.sha256(b"name: well").hexdigest()
    assert requests.request_digest("name: well") == full[:16]
    assert (
        requests.request_digest("name: w\u00e9ll")
        == (hashlib.sha256("name: w\u00e9ll".encode()).hexdigest()[:16])
    )


def test_fields_bound_the_text_and_digest_the_whole_of_it() -> None:
    short = requests.request_fields("name: well")
    assert short == {
        "request": "name: well",
        "request_sha256": requests.request_digest("name: well"),
    }
    text = "{goal: [1, 2, 3], horizon: 5, basis: " + "y" * 500 + "}"
    long = requests.request_fields(text)
    assert long["request"] == text[:200] and long["request_chars"] == len(text)
    assert long["request_sha256"] == requests.request_digest(text)
    assert long["request_sha256"] != requests.request_digest(text[:200])


def test_sample_key_needs_a_writer_stamp_and_sequence_number() -> None:
    info = {"source_timestamp": 17, "publication_sequence_number": 2, "received_timestamp": 20}
    assert requests.sample_key(info, "ab") == (17, 2, "ab")
    assert requests.sample_key(None, "ab") is None
    assert requests.sample_key({"source_timestamp": 17}, "ab") is None
    assert (
        requests.sample_key({"source_timestamp": 0, "publication_sequence_number": 2}, "ab") is None
    )


def test_ledger_answers_each_sample_once_and_forgets_the_oldest() -> None:
    ledger = requests.RequestLedger(capacity=2)
    a, b, c = (1, 1, "x"), (2, 1, "x"), (3, 1, "y")
    assert ledger.first_time(a) and not ledger.first_time(a)
    assert ledger.first_time(b) and ledger.first_time(c)  # a is the oldest: forgotten
    assert len(ledger) == 2 and ledger.first_time(a)
    assert not ledger.first_time(c)
    assert ledger.first_time(None) and ledger.first_time(None)  # no identity: always answered
    with pytest.raises(ValueError, match="capacity: expected > 0, got 0"):
        requests.RequestLedger(capacity=0)

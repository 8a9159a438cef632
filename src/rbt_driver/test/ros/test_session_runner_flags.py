"""The session check judges only the samples the estimator vouches for: its flag mask must be the
BrakeEstimate status bits that say "do not use" or "reduced accuracy" (not LOW_SPEED etc.)."""

from __future__ import annotations


def test_flag_mask_is_the_message_constants() -> None:
    from rbt_driver.ros.session_runner import _FLAGGED

    from rbt_msgs.msg import BrakeEstimate as B

    expected = (B.STATUS_NOT_CALIBRATED | B.STATUS_GAP | B.STATUS_SATURATED | B.STATUS_INVALID_INPUT
                | B.STATUS_SENSOR_TIMEOUT | B.STATUS_WARMUP | B.STATUS_STREAM_MISSING | B.STATUS_TRANSIENT
                | B.STATUS_STREAM_CONFLICT | B.STATUS_DRIVE_UNIDENTIFIED)
    assert expected == _FLAGGED
    # informational bits stay judged: slip is NaN at low speed, but mu is not
    assert not _FLAGGED & (B.STATUS_LOW_SPEED | B.STATUS_NEGATIVE_SPEED | B.STATUS_DUPLICATE | B.STATUS_OUT_OF_ORDER)

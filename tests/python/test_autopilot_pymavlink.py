"""The sim's autopilot emulator, decoded by stock pymavlink (common dialect, MAVLink 2) and compared to truth.

Needs: pip install pymavlink pytest numpy; a built `target/debug/sagscope-sim` (or $SAGSCOPE_SIM).
"""
import csv
import math
import os
import subprocess
from pathlib import Path

import pytest

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")
mavutil = pytest.importorskip("pymavlink.mavutil")

ROOT = Path(__file__).resolve().parents[2]
SIM = Path(os.environ.get("SAGSCOPE_SIM", ROOT / "target" / "debug" / "sagscope-sim"))


@pytest.fixture(scope="module")
def telemetry(tmp_path_factory):
    if not SIM.exists():
        # A clean checkout: build the sim binary the test drives (same profile as the default path).
        subprocess.run(["cargo", "build", "--quiet", "-p", "sagscope-sim", "--bin", "sagscope-sim"],
                       cwd=ROOT, check=True)
    d = tmp_path_factory.mktemp("ap")
    raw, truth = d / "telemetry.mav", d / "truth.csv"
    subprocess.run([str(SIM), "autopilot", str(ROOT / "scenarios" / "smoke.toml"), "--file", str(raw),
                    "--truth", str(truth), "--seconds", "10", "--speed", "0"], check=True)
    conn = mavutil.mavlink_connection(str(raw), dialect="common", notimestamps=True)
    msgs = []
    while True:
        m = conn.recv_match(blocking=False)
        if m is None:
            break
        msgs.append(m)
    rows = {int(r["time_us"]) // 1000: r for r in csv.DictReader(open(truth))}
    return msgs, rows


def by_type(msgs, t):
    return [m for m in msgs if m.get_type() == t]


def test_rates(telemetry):
    msgs, _ = telemetry
    counts = {t: len(by_type(msgs, t)) for t in ["HEARTBEAT", "SYSTEM_TIME", "ATTITUDE_QUATERNION",
                                                "GLOBAL_POSITION_INT", "GPS_RAW_INT",
                                                "GIMBAL_DEVICE_ATTITUDE_STATUS"]}
    assert 10 <= counts["HEARTBEAT"] <= 11 and 10 <= counts["SYSTEM_TIME"] <= 11
    assert 495 <= counts["ATTITUDE_QUATERNION"] <= 501
    assert 99 <= counts["GLOBAL_POSITION_INT"] <= 101
    assert 49 <= counts["GPS_RAW_INT"] <= 51
    assert 199 <= counts["GIMBAL_DEVICE_ATTITUDE_STATUS"] <= 201
    assert all(m.get_header().mlen > 0 for m in msgs)


def test_global_position_units_against_truth(telemetry):
    msgs, rows = telemetry
    n = 0
    for m in by_type(msgs, "GLOBAL_POSITION_INT"):
        r = rows[m.time_boot_ms]
        dlat_m = (m.lat / 1e7 - float(r["lat_deg"])) * math.pi / 180 * 6.37e6
        dlon_m = (m.lon / 1e7 - float(r["lon_deg"])) * math.pi / 180 * 6.37e6 * math.cos(math.radians(float(r["lat_deg"])))
        assert abs(dlat_m) < 0.08 and abs(dlon_m) < 0.08  # RTK noise, σ ≈ 1.2 cm
        assert abs(m.alt / 1e3 - float(r["h_ell_m"])) < 0.1  # geoid undulation 0 in smoke.toml
        assert abs(m.vx / 100 - float(r["v_north_m_s"])) < 0.011
        assert abs(m.vy / 100 - float(r["v_east_m_s"])) < 0.011
        n += 1
    assert n >= 99


def test_gps_raw_fix_and_ellipsoid(telemetry):
    msgs, _ = telemetry
    gps = by_type(msgs, "GPS_RAW_INT")
    assert all(g.fix_type == 6 for g in gps)  # GPS_FIX_TYPE_RTK_FIXED
    assert all(abs(g.alt_ellipsoid - g.alt) < 1 for g in gps)
    assert all(10 <= g.h_acc <= 20 for g in gps)


def quat_angle_deg(a, b):
    dot = abs(sum(x * y for x, y in zip(a, b)))
    return math.degrees(2 * math.acos(min(1.0, dot)))


def test_attitude_and_gimbal_quaternions(telemetry):
    msgs, rows = telemetry
    times = sorted(rows)
    for m in by_type(msgs, "ATTITUDE_QUATERNION")[::10]:
        r = rows[min(times, key=lambda t: abs(t - m.time_boot_ms))]
        if abs(int(r["time_us"]) // 1000 - m.time_boot_ms) > 1:
            continue
        q = [m.q1, m.q2, m.q3, m.q4]
        assert quat_angle_deg(q, [float(r[k]) for k in ("qw", "qx", "qy", "qz")]) < 0.5
    for m in by_type(msgs, "GIMBAL_DEVICE_ATTITUDE_STATUS"):
        assert m.flags & 32  # GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        w, x, y, z = m.q
        # Pitch of the gimbal relative to the (nearly level) body ≈ the scenario's −35°.
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
        assert abs(pitch + 35.0) < 3.0

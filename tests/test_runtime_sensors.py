"""Potentiometer ADC ↔ joint angle (thesis q = 360°·R/R_max) and MPU6050 register conversions."""

import json
import math

import numpy as np
import pytest

from wlocomotion.runtime import (
    STANDARD_GRAVITY,
    EncoderCalibration,
    ImuSample,
    Mpu6050Scale,
)

# --- potentiometer encoders ---------------------------------------------------------------------


def test_quarter_scale_is_90_degrees():
    cal = EncoderCalibration.uniform(["hip"])
    assert np.degrees(cal.adc_to_angle([4095 / 4]))[0] == pytest.approx(90.0)
    assert np.degrees(cal.adc_to_angle([4095]))[0] == pytest.approx(360.0)
    assert cal.adc_to_angle([0])[0] == 0.0
    assert cal.resolution[0] == pytest.approx(2 * math.pi / 4095)


def test_sign_and_offset_applied():
    cal = EncoderCalibration(
        ("a", "b", "c"),
        offset=(0.0, math.pi / 4, math.radians(30)),
        sign=(1, -1, -1),
        adc_full_scale=(4095, 4095, 1023),
    )
    q = np.degrees(cal.adc_to_angle([4095 / 4, 4095 / 4, 1023 / 4]))
    np.testing.assert_allclose(q, [90.0, -45.0, -60.0])  # q = sign · (360°·R/R_max − offset)


def test_travel_other_than_360():
    cal = EncoderCalibration.uniform(["knee"], adc_full_scale=1023, travel_deg=270.0)
    assert np.degrees(cal.adc_to_angle([1023 / 2]))[0] == pytest.approx(135.0)


def test_vectorised_shapes_and_round_trips():
    rng = np.random.default_rng(1)
    cal = EncoderCalibration(
        tuple(f"j{i}" for i in range(8)), offset=rng.uniform(0.5, 1.0, 8), sign=rng.choice([-1, 1], 8)
    )
    adc = rng.integers(1000, 3000, (50, 8))
    angles = cal.adc_to_angle(adc)
    assert angles.shape == (50, 8) and angles.dtype == np.float64
    back = cal.angle_to_adc(angles)
    assert back.dtype == np.uint16 and np.array_equal(back, adc)  # integer counts survive exactly
    q = rng.uniform(-0.4, 0.4, (20, 8))
    err = cal.adc_to_angle(cal.angle_to_adc(q)) - q
    assert np.all(np.abs(err) <= cal.resolution / 2 + 1e-12)  # quantisation: half a count


def test_angle_to_adc_saturates_or_raises():
    cal = EncoderCalibration.uniform(["a"])
    assert cal.angle_to_adc([-0.1])[0] == 0 and cal.angle_to_adc([7.0])[0] == 4095
    with pytest.raises(ValueError, match="outside the potentiometer's travel"):
        cal.angle_to_adc([7.0], clip=False)
    with pytest.raises(ValueError, match="non-finite"):
        cal.angle_to_adc([math.nan])
    with pytest.raises(ValueError, match="last axis must be the 1 joints"):
        cal.adc_to_angle([1, 2])


def test_valid_range_and_zeroing():
    cal = EncoderCalibration(("a", "b"), adc_valid_min=50, adc_valid_max=(4000, 4045))
    np.testing.assert_array_equal(
        cal.adc_in_range([[10, 100], [3000, 4040], [4001, 4046]]), [[False, True], [True, True], [False, False]]
    )
    pose = np.array([0.2, -0.3])
    zeroed = cal.with_zero_at([[1500, 2500], [1502, 2502]], pose)
    np.testing.assert_allclose(zeroed.adc_to_angle([1501, 2501]), pose)
    assert zeroed.adc_valid_max == (4000, 4045)


def test_calibration_json_round_trip(tmp_path):
    cal = EncoderCalibration(("fl_hip", "fl_knee"), offset=(0.1, 2.0), sign=(1, -1), notes="jig, 2024-05")
    text = json.dumps(cal.to_dict())
    assert EncoderCalibration.from_dict(json.loads(text)) == cal
    path = cal.save(tmp_path / "encoders.json")
    assert EncoderCalibration.load(path) == cal and EncoderCalibration.load(path).notes == "jig, 2024-05"
    with pytest.raises(ValueError, match="unknown calibration keys"):
        EncoderCalibration.from_dict({**cal.to_dict(), "ofset": [0, 0]})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"joint_names": ()}, "non-empty"),
        ({"joint_names": ("a", "a")}, "unique"),
        ({"joint_names": ("a",), "sign": 0}, r"sign\[0\]=0"),
        ({"joint_names": ("a",), "sign": 0.5}, "must be integers"),
        ({"joint_names": ("a",), "adc_full_scale": 70000}, "1…65535"),
        ({"joint_names": ("a", "b"), "offset": (1.0, 2.0, 3.0)}, r"offset has shape \(3,\)"),
        ({"joint_names": ("a",), "offset": math.nan}, "non-finite"),
        ({"joint_names": ("a",), "adc_valid_min": 5000}, "adc_valid_min"),
    ],
)
def test_calibration_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EncoderCalibration(**kwargs)


# --- MPU6050 ------------------------------------------------------------------------------------
@pytest.mark.parametrize(("range_g", "lsb"), [(2, 16384), (4, 8192), (8, 4096), (16, 2048)])
def test_accel_sensitivity(range_g, lsb):
    imu = Mpu6050Scale(accel_range_g=range_g)
    assert imu.accel_lsb_per_g == lsb
    np.testing.assert_allclose(imu.accel_to_si([0, -lsb, lsb]), [0, -STANDARD_GRAVITY, STANDARD_GRAVITY])
    assert imu.accel_to_raw([0.0, 0.0, STANDARD_GRAVITY]).tolist() == [0, 0, lsb]


@pytest.mark.parametrize(("range_dps", "lsb"), [(250, 131), (500, 65.5), (1000, 32.8), (2000, 16.4)])
def test_gyro_sensitivity(range_dps, lsb):
    imu = Mpu6050Scale(gyro_range_dps=range_dps)
    assert imu.gyro_lsb_per_dps == lsb
    raw = round(10 * lsb)  # 10 °/s
    assert imu.gyro_to_si([raw, 0, -raw])[0] == pytest.approx(math.radians(raw / lsb))
    assert imu.gyro_to_raw([math.radians(10.0), 0, 0])[0] == raw


def test_temperature():
    assert Mpu6050Scale.temperature_to_celsius(0) == pytest.approx(36.53)
    assert Mpu6050Scale.temperature_to_celsius(-3580) == pytest.approx(36.53 - 3580 / 340)  # ≈ 26.0 °C
    assert int(Mpu6050Scale.celsius_to_raw(25.0)) == round((25.0 - 36.53) * 340)


def test_defaults_and_saturation():
    imu = Mpu6050Scale()
    assert (imu.accel_range_g, imu.gyro_range_dps) == (2, 250)
    assert imu.accel_to_raw([40.0, -40.0, 0.0]).tolist() == [32767, -32768, 0]  # ±2 g range clips
    assert imu.gyro_to_raw([10.0, 0, 0]).tolist() == [32767, 0, 0]
    with pytest.raises(ValueError, match="accel_range_g=3"):
        Mpu6050Scale(accel_range_g=3)
    with pytest.raises(ValueError, match="gyro_range_dps=300"):
        Mpu6050Scale(gyro_range_dps=300)
    with pytest.raises(ValueError, match="non-finite"):
        imu.gyro_to_raw([math.nan, 0, 0])


def test_sample_round_trip_through_the_wire():
    imu = Mpu6050Scale(accel_range_g=4, gyro_range_dps=500)
    accel, gyro = np.array([0.5, -1.0, 9.7]), np.array([0.1, -0.2, 0.3])
    sample = imu.make_sample(2**32 + 5, accel, gyro, temperature=30.0, seq=4)
    assert sample.timestamp_us == 5
    reading = imu.convert(ImuSample.decode(sample.encode()))
    np.testing.assert_allclose(reading.accel, accel, atol=imu.accel_scale / 2)
    np.testing.assert_allclose(reading.gyro, gyro, atol=imu.gyro_scale / 2)
    assert reading.temperature == pytest.approx(30.0, abs=1 / 340)

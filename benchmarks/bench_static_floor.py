"""What sets skyhold's static tracking error: gyro noise against the camera's age.

Runs the batch twin (``skyhold sim compare``'s static case, seed 0, 15 s) on the skyhold
profile with the preset's gyro noise and without it, and with the profile's camera
(15 fps, 114.8 ms) and a 30 fps, 60 ms one; prints the true LOS error RMS and max (mrad).
Usage: ``python benchmarks/bench_static_floor.py`` (about a minute).
"""

from __future__ import annotations

import dataclasses

from skyhold.plant_emulator import compare
from skyhold.plant_emulator.plant_params import PlantParams, load_preset
from skyhold.schemas.profiles import ControlProfile, load_profile


def _run(label: str, plant: PlantParams, profile: ControlProfile) -> None:
    row = compare.compare(15.0, 0, plant, cases=("static",), reference=profile, profile=profile)
    print(f"{label:<38} rms {row[0]['rms_mrad']:.4f} mrad, max {row[0]['max_mrad']:.4f} mrad")


def main() -> None:
    sky = load_profile("skyhold")
    assert sky.camera is not None
    plant = load_preset()
    quiet = plant.with_(gyro_noise=0.0, gyro_walk=0.0)
    fast = dataclasses.replace(
        sky, camera=dataclasses.replace(sky.camera, frame_rate_hz=30.0, latency_s=0.06)
    )
    print(f"gyro noise {plant.gyro_noise} deg/s/rtHz, bias walk {plant.gyro_walk} deg/s/rts")
    _run("skyhold (15 fps, 114.8 ms camera)", plant, sky)
    _run("  gyro noise and walk 0", quiet, sky)
    _run("camera 30 fps, 60 ms", plant, fast)
    _run("  gyro noise and walk 0", quiet, fast)


if __name__ == "__main__":
    main()

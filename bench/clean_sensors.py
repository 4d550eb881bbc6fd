"""The default campaign recorded by sensors without latency (issue "A learned model that is right in closed loop from
the brake onset"): the simplest rung for the physics graph's tyre fit. Every channel of the simulated car is read at
the instant it is sampled (noise, quantisation, the CAN frames and the decoder as in the default campaign), the logs
are written and decoded into ``DIR/decoded``. A fit on them (``python bench/physics_fit.py DIR/model --decoded
DIR/decoded``, then ``python bench/tyre_identification.py DIR/model``) tells whether the sensors' timing is what
keeps a fitted tyre curve from the car's. MLflow runs go to a store under ``DIR``.
Usage: ``python bench/clean_sensors.py DIR [--params params.yaml]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--params", default="params.yaml")
    a = ap.parse_args()
    os.environ["REINVBC_HOME"] = str((a.dir / "home").resolve())
    from pipeline.config import collect_config, decode_config, load_params
    from pipeline.sim import sensors
    from pipeline.stages import collect, decode

    for name, (_, std, res, nonneg) in list(sensors.SENSOR_SPEC.items()):
        sensors.SENSOR_SPEC[name] = (0.0, std, res, nonneg)  # read at the sampling instant
    params = load_params(a.params)
    collect.run(a.params, a.dir / "raw", metrics_path=a.dir / "collect.json")
    campaign = collect_config(params).campaign.name
    decode.run([a.dir / "raw" / campaign], decode_config(params), a.dir / "decoded", a.dir / "decode.json",
               track=False)
    print(f"decoded into {a.dir / 'decoded'}")


if __name__ == "__main__":
    main()

"""The baseline of the season bench: a plain Python loop of the study's kind of stack.

It steps the heatflex house FMU through FMPy's FMU2Slave every 60 s and asks the ONNX policy
through onnxruntime for an action every 300 s, over 1 January to 31 March of the simulation
calendar, and prints the season's electricity. The observation is built from the FMU's outputs
and the time of day and year only (no price, CO2 or flexibility features, which would cost a
Python loop more): a lean yardstick, so the speed ratio against it is a lower bound.

Written once as the yardstick of `scripts/bench-season.sh`; do not change it, or the ratios of
later runs no longer compare with earlier ones.

    python benches/baseline/season_fmpy_loop.py HOUSE.fmu POLICY.onnx
"""

import math
import sys

import numpy as np
import onnxruntime
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

COMMUNICATION_S = 60.0
STEPS_PER_CONTROL = 5
SEASON_START_S = 0.0
SEASON_END_S = 91 * 86400.0  # 1 January .. 31 March 2024 (a leap year)
YEAR_S = 366 * 86400.0

# The heating curve of the house's defaults (docs/model.md): 40 degC at 0 degC outdoors,
# 0.6 K per K colder, 3 K per offset step, 20..60 degC.
CURVE_AT_0C, CURVE_SLOPE, CURVE_STEP, CURVE_MIN, CURVE_MAX = 40.0, 0.6, 3.0, 20.0, 60.0


def main(fmu_path, onnx_path):
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(fmu_path),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="baseline",
    )
    slave.instantiate()
    slave.setupExperiment(startTime=SEASON_START_S)
    slave.enterInitializationMode()
    slave.exitInitializationMode()

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    session = onnxruntime.InferenceSession(onnx_path, options, providers=["CPUExecutionProvider"])

    inputs = [vr["hpSet"], vr["loaCirPumMod"]]
    outputs = [
        vr[name]
        for name in (
            "tankTemperature",
            "indoorTemperature",
            "outdoorTemperature",
            "globalHorizontalIrradiance",
            "heatPumpElectricPower",
            "electricEnergy",
        )
    ]
    observation = np.zeros((1, 28), dtype=np.float32)
    t = SEASON_START_S
    while t < SEASON_END_S:
        tank, indoor, outdoor, ghi, power, _ = slave.getReal(outputs)
        observation[0, 0] = math.sin(2 * math.pi * (t % 86400) / 86400)
        observation[0, 1] = math.cos(2 * math.pi * (t % 86400) / 86400)
        observation[0, 2] = math.sin(2 * math.pi * t / YEAR_S)
        observation[0, 3] = math.cos(2 * math.pi * t / YEAR_S)
        observation[0, 4] = tank
        observation[0, 5] = indoor
        observation[0, 8] = power
        observation[0, 15] = outdoor
        observation[0, 16] = ghi
        observation[0, 24] = 21.0
        action = session.run(["action"], {"observation": observation})[0][0]
        offset = int(action[0]) - 3
        pump = int(action[1]) / 10.0
        setpoint = CURVE_AT_0C - CURVE_SLOPE * outdoor + offset * CURVE_STEP
        setpoint = min(max(setpoint, CURVE_MIN), CURVE_MAX)
        for _ in range(STEPS_PER_CONTROL):
            slave.setReal(inputs, [setpoint, pump])
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=COMMUNICATION_S)
            t += COMMUNICATION_S
    energy_j = slave.getReal([vr["electricEnergy"]])[0]
    slave.terminate()
    slave.freeInstance()
    print(f"season electricity {energy_j / 3.6e6:.1f} kWh")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

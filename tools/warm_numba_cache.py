"""Compile the project's numba kernels into their on-disk caches.

The vcan tier's virtual machine emulates a CPU other than the host's, so the host's cached
machine code does not match it and every node process there would compile again (minutes at
ten times slower Python). The tier runs this on the host with ``NUMBA_CPU_NAME=generic`` and
sets the same in the guest: both then share one portable cache entry.
"""

from bench.metric_kernels import warm_up as warm_metric_kernels
from hil_common.frame_kernel import warm_up as warm_frame_kernels
from plant_emulator.config import PlantConfig
from plant_emulator.plant import Plant
from soft_ecu.controller import ClutchController
from soft_ecu.design_model import DesignModel
from soft_ecu.diagnostics import Diagnostics
from soft_ecu.ecu_logic import ShiftCommand, shift_trajectory
from soft_ecu.enhanced import EnhancedController

if __name__ == "__main__":
    plant = Plant(PlantConfig.from_preset("short-rigid"))
    plant.advance(plant.i_rest, plant.config.h)
    shift_trajectory(ShiftCommand.FULL_SHIFT, 0.5, 0.0)
    shift_trajectory(ShiftCommand.FULL_SHIFT, 0.5, 0.0, lazy=True).rows_through(0)  # the ECU's: made as read
    ClutchController(DesignModel(), 1e-3)  # compiles the control kernel at construction
    EnhancedController(DesignModel(), 1e-3).step(0.0, 0.4e6, 5e6, 0.0)
    Diagnostics(DesignModel(), 1e-3).sample(0.0, 0.4e6, 5e6, 0.0, 0.0, 0.4e6, True)  # the ECU's per-sample checks
    warm_frame_kernels()  # every node's frame packing and checking (hil_common.frame_kernel)
    warm_metric_kernels()  # the run's figures over a chunk of frames (bench.metric_kernels)
    print("numba caches warm")

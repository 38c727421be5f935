"""A node is ready when it is built: nothing is compiled (or loaded from numba's cache), and no frame
encoder built, after that, so a node process's first tick after READY does not wait for a compiler."""

import subprocess
import sys

SCRIPT = r"""
import sys
from numba.core.registry import CPUDispatcher

from bench.orchestrator import build_ecu_node, build_plant_node
from bench.scenario import from_dict
from hil_common.bus import embedded_settings, open_bus
from hil_common.embedded_bus import channel_of
from hil_common.lockstep import LockstepScheduler
from hil_common.phases import PhaseSchedule

def compiled():
    out = {}
    for name, module in list(sys.modules.items()):
        if name.split(".")[0] in ("plant_emulator", "soft_ecu", "hil_common", "bench"):
            for attr, value in vars(module).items():
                if isinstance(value, CPUDispatcher):
                    out[f"{name}.{attr}"] = len(value.signatures)
    return out

scenario = from_dict({"name": "warm", "lead_in": 0.01, "shift": [{"command": "full", "T": 0.25, "dwell": 0.01},
                                                                 {"command": "open", "T": 0.25, "dwell": 0.01},
                                                                 {"command": "close", "T": 0.25, "dwell": 0.01}]})
settings = embedded_settings()
plant = build_plant_node(open_bus(settings), scenario, scenario.lockstep_tick_s)
ecu = build_ecu_node(open_bus(settings), scenario)
def encoders():  # the frame encoders each node has built (compiled kernels, generated code) by own signals
    return {f"{n.NAME}.{name}": (sorted(e.encoder._kernels), sorted(e.encoder._own_encoders))
            for n in (plant, ecu) for name, e in n.tx.items() if e.encoder is not None}

ready, ready_encoders = compiled(), encoders()  # the moment a node process prints READY
from bench.bench_node import BenchNode
from bench.metrics import expected_periods
bench = BenchNode(open_bus(settings), scenario, periods=expected_periods(scenario, plant.codec))
nodes = [bench, plant, ecu]
sched = LockstepScheduler(scenario.lockstep_tick_s, PhaseSchedule.of_nodes(nodes), nodes, channel=channel_of(bench.bus))
for tick in range(int(scenario.duration / scenario.lockstep_tick_s)):
    sched.tick(tick)
after = compiled()
assert ready, "no compiled function found: the test looks in the wrong place"
new = {k: (ready.get(k, 0), v) for k, v in after.items() if v != ready.get(k, 0)}
built = {k: (ready_encoders[k], v) for k, v in encoders().items() if v != ready_encoders[k]}
print("NEW", new, "ENCODERS BUILT AFTER READY", built)
sys.exit(1 if new or built else 0)
"""


def test_nothing_is_compiled_after_the_nodes_are_built():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600,
                         stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stdout + out.stderr[-2000:]

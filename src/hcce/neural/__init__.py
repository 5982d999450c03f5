"""The neural model (model.md §3): cortical agents, link agents, plasticity rules, network step.

Typical use::

    spec = NetworkSpec(agents=(AgentSpec("PPC", (5, 5), (3, 3)), ...), links=(...), motor="SC")
    params = build_params(spec, genomes)          # genomes: name -> [B, d] in [0, 1]
    state = init_state(params)
    state = step(params, state, sensors)          # sensors: [B, 24]
    wheels = motor_command(params, state)         # [B, 2] m/s

``hcce.neural.reference`` is the plain NumPy oracle of all of it.
"""

from hcce.neural.config import NeuralConfig
from hcce.neural.genome import (
    SET_NAMES,
    SYNAPSE_SETS,
    CorticalGenes,
    GenomeError,
    decode_cortical,
    decode_link,
)
from hcce.neural.network import (
    NetworkState,
    excitatory_outputs,
    init_state,
    motor_command,
    simulate,
    step,
)
from hcce.neural.params import (
    AgentParams,
    DecodedAgent,
    NetworkParams,
    build_params,
    decode_network,
)
from hcce.neural.rules import RULE_NAMES
from hcce.neural.spec import (
    CORTICAL_GENOME_LENGTH,
    AgentSpec,
    LinkSpec,
    NetworkSpec,
    NetworkSpecError,
    SensorSpec,
)

__all__ = [
    "CORTICAL_GENOME_LENGTH",
    "RULE_NAMES",
    "SET_NAMES",
    "SYNAPSE_SETS",
    "AgentParams",
    "AgentSpec",
    "CorticalGenes",
    "DecodedAgent",
    "GenomeError",
    "LinkSpec",
    "NetworkParams",
    "NetworkSpec",
    "NetworkSpecError",
    "NetworkState",
    "NeuralConfig",
    "SensorSpec",
    "build_params",
    "decode_cortical",
    "decode_link",
    "decode_network",
    "excitatory_outputs",
    "init_state",
    "motor_command",
    "simulate",
    "step",
]

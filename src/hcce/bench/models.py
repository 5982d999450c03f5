"""Network specs of the paper's models at docs/model.md §7 sizes, for benchmarks.

The experiments declare these in model files; the benchmarks build
the stage-2 network here, straight from docs/model.md §7's grids and links.
"""

from __future__ import annotations

from hcce.neural.spec import AgentSpec, LinkSpec, NetworkSpec

GRIDS = {
    "PPC": ((5, 5), (3, 3)),
    "PFC": ((6, 6), (3, 3)),
    "PM": ((5, 5), (3, 3)),
    "VTA": ((4, 4), (2, 2)),
    "M1": ((5, 5), (3, 3)),
    "SC": ((4, 4), (2, 2)),
}
STAGE2_LINKS = (
    "distance->PPC",
    "light->PPC",
    "PPC->M1",
    "M1->SC",
    "distance->SC",
    "PPC->PFC",
    "PFC->M1",
    "PFC->PM",
    "PM->M1",
    "reward->VTA",
    "VTA->PFC",
    "VTA->PM",
)


def stage2_spec() -> NetworkSpec:
    """The redesigned model of docs/model.md §7 stage 2 (PFC->M1 kept)."""
    agents = tuple(AgentSpec(name, e, i) for name, (e, i) in GRIDS.items())
    links = tuple(LinkSpec(*name.split("->")) for name in STAGE2_LINKS)
    return NetworkSpec(agents=agents, links=links, motor="SC")


def tiny_spec() -> NetworkSpec:
    """A two-agent network for smoke runs of the benchmarks."""
    return NetworkSpec(
        agents=(AgentSpec("A", (3, 3), (2, 2)), AgentSpec("SC", (2, 2), (1, 1))),
        links=(LinkSpec("distance", "A"), LinkSpec("A", "SC")),
        motor="SC",
    )

"""The neural model (DESIGN §3): cortical agents, link agents, plasticity rules, network step."""

"""Experiments (model.md §7): experiment files -> species hierarchy, fitness expressions and the
evaluator; the shipped stages (motor, wm-ss, wm-os, redesign) and their demo versions."""

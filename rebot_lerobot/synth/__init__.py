"""Sim-to-real synthesis (ReBot III-C): composite the sim robot and new object over the real background,
rewrite the instruction, keep the real actions (:mod:`~rebot_lerobot.synth.variant`)."""

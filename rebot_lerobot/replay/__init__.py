"""Real-to-sim replay: the twin follows a real episode with a new object (ReBot III-A).

Importing this package registers ``rebot/Replay-v0`` with Gymnasium.
"""

import gymnasium

ENV_ID = "rebot/Replay-v0"

if ENV_ID not in gymnasium.registry:
    # No max_episode_steps here: an episode's length is the recording's, and the env truncates itself.
    gymnasium.register(id=ENV_ID, entry_point="rebot_lerobot.replay.env:ReplayEnv")

__all__ = ["ENV_ID"]

"""The digital twin: robots from MuJoCo Menagerie, cameras, objects, and the scene that joins them.

No knowledge of datasets here: sources turn datasets into :class:`~rebot_lerobot.episode.Episode`
records, and the replay stage drives the twin from them.
"""

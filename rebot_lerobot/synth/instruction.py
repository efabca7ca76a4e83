"""Instruction rewriting: swap the original object (and container) phrase for the new ones' nouns.

ReBot assigns a new instruction by replacing the object ("yellow mug" -> "spoon") and the container
("table" -> "towel") in the original. Robot-dataset instructions are short imperatives, so a small
grammar finds the phrases without a language model: a manipulation verb, an optional particle,
the object's noun phrase, then a preposition that introduces the target ("on", "into", "behind",
"in front of", ...) and the container's noun phrase. When the grammar does not match (or the
instruction is empty), a clear template is used and the result says so.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

VERBS = (
    "pick up", "pick", "put", "place", "move", "take", "set", "lift", "grab", "grasp", "push", "bring",
    "transfer", "drop", "stack", "slide", "relocate", "get", "carry", "position",
)  # fmt: skip
PREPOSITIONS = (
    "in front of", "to the left of", "to the right of", "on top of", "next to", "close to", "away from",
    "inside", "into", "onto", "on", "in", "to", "towards", "toward", "behind", "beside", "near", "under",
    "over", "from", "at", "off",
)  # fmt: skip
SOURCE_PREPOSITIONS = ("from", "off", "of", "at")
"""Prepositions that do not introduce where the object goes ("from the table", "tip of the duvet")."""
DETERMINERS = r"(?:the|a|an|that|this|some)"
_VERB = re.compile(r"\b(?:" + "|".join(re.escape(v) for v in VERBS) + r")\b(?:\s+(?:up|down))?\s+", re.IGNORECASE)
_DETERMINER = re.compile(rf"^{DETERMINERS}\s+", re.IGNORECASE)
_BOUNDARY = re.compile(
    r"\s+(?:" + "|".join(re.escape(p) for p in PREPOSITIONS) + r"|and|then)\s+|[,.;!]|$", re.IGNORECASE
)
_TARGET = re.compile(
    r"\s(?P<prep>" + "|".join(re.escape(p) for p in PREPOSITIONS if p not in SOURCE_PREPOSITIONS) + r")\s+",
    re.IGNORECASE,
)
_END = re.compile(r"\s+(?:and|then)\s+|[,.;!]|$", re.IGNORECASE)


def _noun_phrase(text: str, start: int, end_pattern: re.Pattern[str]) -> tuple[int, int]:
    """Span of the noun phrase starting at ``start`` (determiner skipped), ending at ``end_pattern``."""
    determiner = _DETERMINER.match(text[start:])
    if determiner:
        start += determiner.end()
    stop = end_pattern.search(text, start)
    return start, stop.start() if stop else len(text)


@dataclass(frozen=True)
class RewrittenInstruction:
    """A rewritten instruction and how it was made.

    Attributes:
        text: The new instruction.
        original: The instruction it came from.
        object_phrase: The original object phrase that was replaced ("" when none was found).
        container_phrase: The original container phrase that was replaced ("" when none).
        used_template: True when no phrase could be found and the template was used.
    """

    text: str
    original: str
    object_phrase: str
    container_phrase: str
    used_template: bool

    def to_json(self) -> dict[str, object]:
        return dict(self.__dict__)


def template_instruction(object_phrase: str, container_phrase: str | None) -> str:
    """The fallback instruction: ``"pick up the X"`` or ``"put the X on the Y"``."""
    if container_phrase:
        return f"put the {object_phrase} on the {container_phrase}"
    return f"pick up the {object_phrase}"


def rewrite_instruction(original: str, object_phrase: str, container_phrase: str | None = None) -> RewrittenInstruction:
    """Replace the object (and, when given, container) phrase of ``original``.

    The object is the noun phrase after the first manipulation verb; the container is the noun
    phrase after the last preposition that says where the object goes ("in", "on", "behind", ...,
    not "from" or "of"). Everything else of the instruction is kept.

    Args:
        original: The real episode's instruction.
        object_phrase: The new object's noun phrase ("spoon").
        container_phrase: The new container's noun phrase ("towel"), or ``None`` to keep the
            original target.

    Returns:
        The rewritten instruction; ``used_template`` tells whether the grammar failed.
    """
    text = original.strip()
    verb = _VERB.search(text) if text else None
    if verb is None:
        return RewrittenInstruction(template_instruction(object_phrase, container_phrase), original, "", "", True)
    object_start, object_stop = _noun_phrase(text, verb.end(), _BOUNDARY)
    if object_stop <= object_start:
        return RewrittenInstruction(template_instruction(object_phrase, container_phrase), original, "", "", True)
    old_object = text[object_start:object_stop]
    old_container = ""
    container_span = None
    targets = list(_TARGET.finditer(text, object_stop))
    if targets:
        container_span = _noun_phrase(text, targets[-1].end(), _END)
        old_container = text[container_span[0] : container_span[1]]
    if container_span is not None and container_phrase:
        text = text[: container_span[0]] + container_phrase + text[container_span[1] :]
    elif container_span is None and container_phrase:
        text = text[:object_stop] + f" and put it on the {container_phrase}" + text[object_stop:]
    text = text[:object_start] + object_phrase + text[object_stop:]
    if not re.match(DETERMINERS + r"\s", text[verb.end() :], re.IGNORECASE):
        text = text[: verb.end()] + "the " + text[verb.end() :]
    return RewrittenInstruction(text, original, old_object, old_container, False)

"""Language commands -> goal and the I_C preference vector (rule-based parser, optional chat-completions backend)."""
from __future__ import annotations

from navidiff.language.backend import BackendError, ChatBackend, make_parser
from navidiff.language.parser import RuleParser, load_places
from navidiff.language.schema import COMMAND_SCHEMA, Command, CommandError, validate_reply

__all__ = ["COMMAND_SCHEMA", "BackendError", "ChatBackend", "Command", "CommandError",
           "RuleParser", "load_places", "make_parser", "validate_reply"]

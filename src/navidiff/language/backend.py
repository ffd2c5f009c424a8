"""Optional chat-model backend and the parser factory.

`ChatBackend` sends a command to any OpenAI-compatible chat-completions endpoint (stdlib
``urllib`` only), asks for a JSON object in the shape of `COMMAND_SCHEMA` and checks the reply
with `validate_reply`, so its result is the same `Command` the rule parser returns. Nothing
touches the network unless ``backend: chat`` is set and a URL is given (conf/language/default.yaml).
"""
from __future__ import annotations

import ipaddress
import json
import os
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Any, Mapping, Sequence

from navidiff.language.parser import RuleParser, load_places
from navidiff.language.schema import COMMAND_SCHEMA, Command, CommandError, place_key, validate_reply

REPO_ROOT = Path(__file__).resolve().parents[3]
BACKENDS = ("rules", "chat")
_CFG_KEYS = {"_target_", "backend", "places", "v_pref", "max_goal_distance", "chat"}
_CHAT_KEYS = {"url", "model", "timeout", "api_key_env"}


class BackendError(RuntimeError):
    """The chat endpoint could not be reached, timed out, failed or answered outside the schema."""


def _system_prompt(places: Mapping[str, tuple[float, float]], v_pref: float) -> str:
    known = "\n".join(f"- {name}: [{xy[0]:g}, {xy[1]:g}]" for name, xy in sorted(places.items())) or "- (none)"
    return (
        "You turn a robot navigation command into JSON. Answer with one JSON object only, no prose, "
        f"matching this JSON schema:\n{json.dumps(COMMAND_SCHEMA)}\n"
        "Rules: goal is [x, y] in metres (world frame) when the command gives coordinates; place is one of "
        "the known place names below when the command names one (then goal may be null); social_distance "
        "is the gap in metres to keep from people; passing_side is -1 to pass people on the left, 1 on the "
        f"right, 0 either side; speed_fraction is the wanted speed divided by the robot's preferred speed "
        f"{v_pref:g} m/s. Use null for anything the command does not say.\nKnown places (name: [x, y]):\n{known}"
    )


def _is_loopback(url: str) -> bool:
    host = urllib.parse.urlsplit(url).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ChatBackend:
    """Command parser backed by an OpenAI-compatible ``/chat/completions`` endpoint.

    Args:
        url: base URL such as ``http://127.0.0.1:8000/v1``; requests go to ``{url}/chat/completions``.
        model: model name sent in the request.
        timeout: seconds allowed per socket operation of the request.
        api_key_env: environment variable holding a key sent as ``Authorization: Bearer``; None sends none.
        places: known place names -> (x, y), listed in the system prompt and used to check the reply.
        v_pref: the robot's preferred speed in m/s, given to the model for m/s -> fraction.

    Raises:
        BackendError: (at construction) ``api_key_env`` names an unset variable.
    """

    def __init__(self, url: str, model: str, timeout: float = 10.0, api_key_env: str | None = None,
                 places: Mapping[str, Sequence[float]] | None = None, v_pref: float = 1.0) -> None:
        if not isinstance(url, str) or not url.startswith(("http://", "https://")):
            raise ValueError(f"language.chat.url: {url!r} must be an http(s) base URL such as http://127.0.0.1:8000/v1")
        if not isinstance(model, str) or not model:
            raise ValueError(f"language.chat.model: {model!r} must be a non-empty model name")
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or timeout <= 0:
            raise ValueError(f"language.chat.timeout: {timeout!r} must be a positive number of seconds")
        self.url = url.rstrip("/") + "/chat/completions"
        self.model, self.timeout = model, float(timeout)
        self.places = {place_key(k): (float(v[0]), float(v[1])) for k, v in (places or {}).items()}
        self.v_pref = float(v_pref)
        self._headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if api_key_env:
            key = os.environ.get(api_key_env)
            if not key:
                raise BackendError(f"language.chat.api_key_env: environment variable {api_key_env!r} is not set")
            self._headers["Authorization"] = f"Bearer {key}"
        # a local server must not be sent through an http_proxy from the environment
        handlers = [urllib.request.ProxyHandler({})] if _is_loopback(self.url) else []
        self._opener = urllib.request.build_opener(*handlers)
        self.system_prompt = _system_prompt(self.places, self.v_pref)

    def request_body(self, text: str) -> dict[str, Any]:
        """The JSON body posted for ``text``."""
        return {"model": self.model, "temperature": 0, "response_format": {"type": "json_object"},
                "messages": [{"role": "system", "content": self.system_prompt}, {"role": "user", "content": text}]}

    def parse(self, text: str) -> Command:
        """Ask the endpoint to parse ``text``.

        Raises:
            CommandError: empty text (no request is sent).
            BackendError: timeout (names URL and timeout), HTTP error (names the status), unreachable
                endpoint, or a reply that is not JSON or violates the schema (names what and quotes
                the first 200 characters of the reply).
        """
        if not isinstance(text, str) or not text.strip():
            raise CommandError("empty command: say where to go and/or how (distance, side, speed)")
        data = json.dumps(self.request_body(text)).encode()
        req = urllib.request.Request(self.url, data=data, headers=self._headers, method="POST")
        try:
            with self._opener.open(req, timeout=self.timeout) as resp:
                raw = resp.read().decode("utf-8", errors="replace")
        except urllib.error.HTTPError as e:
            body = e.read().decode("utf-8", errors="replace")[:200]
            raise BackendError(f"chat endpoint {self.url} answered HTTP {e.code} {e.reason}: {body!r}") from e
        except (TimeoutError, urllib.error.URLError) as e:
            reason = getattr(e, "reason", e)
            if isinstance(reason, TimeoutError) or isinstance(e, TimeoutError):
                raise BackendError(f"chat endpoint {self.url} did not answer within the timeout of "
                                   f"{self.timeout:g} s (language.chat.timeout)") from e
            raise BackendError(f"chat endpoint {self.url} cannot be reached: {reason}") from e
        return self._read_reply(raw, text)

    def _read_reply(self, raw: str, text: str) -> Command:
        try:
            content = json.loads(raw)["choices"][0]["message"]["content"]
        except (ValueError, KeyError, IndexError, TypeError) as e:
            raise BackendError(f"chat endpoint {self.url} sent no choices[0].message.content: {raw[:200]!r}") from e
        if not isinstance(content, str):
            raise BackendError(f"chat reply content is not a string: {str(content)[:200]!r}")
        body = content.strip()
        if body.startswith("```"):  # some models fence JSON even in json_object mode
            body = body.strip("`").removeprefix("json").strip()
        try:
            obj = json.loads(body)
        except ValueError as e:
            raise BackendError(f"chat reply is not valid JSON ({e}): {content[:200]!r}") from e
        try:
            return validate_reply(obj, self.places, text=text)
        except ValueError as e:
            raise BackendError(f"chat reply violates the command schema: {e}; reply: {content[:200]!r}") from e


def _resolve(path: str | Path) -> Path:
    p = Path(path)
    return p if p.is_absolute() else REPO_ROOT / p


def make_parser(cfg: Any = None) -> RuleParser | ChatBackend:
    """The command parser a ``language`` config node asks for (conf/language/default.yaml).

    Args:
        cfg: mapping or OmegaConf node with ``backend`` (rules | chat), ``places`` (YAML path, relative
            to the repo root, or null), ``v_pref`` and ``chat.{url, model, timeout, api_key_env}``;
            None reads conf/language/default.yaml.

    Raises:
        ValueError: an unknown key or backend, or ``backend: chat`` without ``chat.url`` / ``chat.model``.
    """
    if cfg is None:
        import yaml

        cfg = yaml.safe_load((REPO_ROOT / "conf" / "language" / "default.yaml").read_text())
    elif not isinstance(cfg, Mapping) or type(cfg).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_container(cfg, resolve=True)
    extra = sorted(set(cfg) - _CFG_KEYS)
    if extra:
        raise ValueError(f"language: unknown keys {extra}; allowed: {sorted(_CFG_KEYS - {'_target_'})}")
    backend = cfg.get("backend", "rules")
    if backend not in BACKENDS:
        raise ValueError(f"language.backend: {backend!r} is not allowed; allowed: {', '.join(BACKENDS)}")
    places = load_places(_resolve(cfg["places"])) if cfg.get("places") else {}
    v_pref = cfg.get("v_pref", 1.0)
    if backend == "rules":
        return RuleParser(places, v_pref=v_pref, max_goal_distance=cfg.get("max_goal_distance", 100.0))
    chat = dict(cfg.get("chat") or {})
    extra = sorted(set(chat) - _CHAT_KEYS)
    if extra:
        raise ValueError(f"language.chat: unknown keys {extra}; allowed: {sorted(_CHAT_KEYS)}")
    for key in ("url", "model"):
        if not chat.get(key):
            raise ValueError(f"language.chat.{key} is {chat.get(key)!r}; backend=chat needs it "
                             "(opt-in, see docs/language.md)")
    return ChatBackend(chat["url"], chat["model"], timeout=chat.get("timeout", 10.0),
                       api_key_env=chat.get("api_key_env"), places=places, v_pref=v_pref)

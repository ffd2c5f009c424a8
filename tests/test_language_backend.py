"""Chat backend against a local chat-completions server in this process (127.0.0.1 only), and make_parser."""
from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Iterator

import pytest

from navidiff.language.backend import BackendError, ChatBackend, make_parser
from navidiff.language.parser import RuleParser
from navidiff.language.schema import COMMAND_SCHEMA, Command, CommandError, validate_reply

PLACES = {"door": (4.0, 0.0), "kitchen": (-3.0, 2.5)}
CONF = Path(__file__).resolve().parents[1] / "conf" / "language"


class _Handler(BaseHTTPRequestHandler):
    state: dict[str, Any] = {}

    def do_POST(self) -> None:  # noqa: N802 (http.server's name)
        st = self.state
        body = self.rfile.read(int(self.headers["Content-Length"]))
        st["requests"].append({"path": self.path, "body": json.loads(body), "auth": self.headers.get("Authorization")})
        time.sleep(st.get("sleep", 0.0))
        status = st.get("status", 200)
        if status == 200:
            reply = {"id": "x", "object": "chat.completion", "model": st["requests"][-1]["body"]["model"],
                     "choices": [{"index": 0, "finish_reason": "stop",
                                  "message": {"role": "assistant", "content": st["content"]}}]}
            out = json.dumps(reply).encode()
        else:
            out = b'{"error": "boom"}'
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(out)))
            self.end_headers()
            self.wfile.write(out)
        except OSError:  # the client gave up (timeout test)
            pass

    def log_message(self, *args: Any) -> None:
        pass


@pytest.fixture(scope="module")
def server() -> Iterator[str]:
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    srv.daemon_threads = True
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}/v1"
    finally:
        srv.shutdown()
        srv.server_close()
        thread.join(timeout=5)


@pytest.fixture
def state() -> dict[str, Any]:
    _Handler.state = {"requests": [], "content": "{}"}
    return _Handler.state


def _backend(url: str, timeout: float = 5.0) -> ChatBackend:
    return ChatBackend(url, "tiny-model", timeout=timeout, places=PLACES, v_pref=1.0)


def test_valid_reply_and_request_shape(server: str, state: dict[str, Any]) -> None:
    state["content"] = json.dumps({"goal": None, "place": "Door", "social_distance": 1.0, "passing_side": 1,
                                   "speed_fraction": 0.5})
    text = "go to the door and keep at least one metre from people"
    cmd = _backend(server + "/").parse(text)
    assert cmd == Command(goal=(4.0, 0.0), place="door", social_distance=1.0, passing_side=1, speed_fraction=0.5,
                          text=text)
    (req,) = state["requests"]
    assert req["path"] == "/v1/chat/completions" and req["auth"] is None
    body = req["body"]
    assert body["model"] == "tiny-model" and body["temperature"] == 0
    assert body["response_format"] == {"type": "json_object"}
    system, user = body["messages"]
    assert system["role"] == "system" and user == {"role": "user", "content": text}
    assert "door: [4, 0]" in system["content"] and "kitchen" in system["content"]
    assert json.dumps(COMMAND_SCHEMA) in system["content"]


def test_coordinates_fenced_reply_and_api_key(server: str, state: dict[str, Any],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NAVIDIFF_TEST_KEY", "sekret")
    state["content"] = '```json\n{"goal": [3, -2], "speed_fraction": 1}\n```'
    cmd = ChatBackend(server, "m", timeout=5.0, api_key_env="NAVIDIFF_TEST_KEY").parse("go to (3, -2) fast")
    assert (cmd.goal, cmd.place, cmd.speed_fraction, cmd.passing_side) == ((3.0, -2.0), None, 1.0, None)
    assert state["requests"][0]["auth"] == "Bearer sekret"
    monkeypatch.delenv("NAVIDIFF_TEST_KEY")
    with pytest.raises(BackendError, match="NAVIDIFF_TEST_KEY"):
        ChatBackend(server, "m", api_key_env="NAVIDIFF_TEST_KEY")


def test_malformed_reply(server: str, state: dict[str, Any]) -> None:
    state["content"] = "Sure! The robot should go to the door."
    with pytest.raises(BackendError, match=r"not valid JSON.*Sure! The robot"):
        _backend(server).parse("go to the door")


@pytest.mark.parametrize(("reply", "parts"), [
    ({"passing_side": 2}, ["'passing_side'", "2", "allowed: -1, 0, 1 or null"]),
    ({"place": "moon"}, ["'place'", "unknown place 'moon'", "known places: door, kitchen"]),
    ({"social_distance": 20}, ["'social_distance'", "20 m", "[0, 3]"]),
    ({"speed_fraction": 0}, ["'speed_fraction'", "(0, 1]"]),
    ({"goal": [1]}, ["'goal'", "[x, y]"]),
    ({"speed": 1}, ["unknown keys ['speed']"]),
    ([1, 2], ["JSON object"]),
])
def test_schema_violations(server: str, state: dict[str, Any], reply: Any, parts: list[str]) -> None:
    state["content"] = json.dumps(reply)
    with pytest.raises(BackendError) as info:
        _backend(server).parse("anything")
    msg = str(info.value)
    assert "violates the command schema" in msg and json.dumps(reply)[:200] in msg
    for part in parts:
        assert part in msg, msg


def test_http_error_names_status(server: str, state: dict[str, Any]) -> None:
    state["status"] = 500
    with pytest.raises(BackendError, match=r"HTTP 500.*boom"):
        _backend(server).parse("go to the door")


def test_timeout_names_url_and_timeout(server: str, state: dict[str, Any]) -> None:
    state["sleep"] = 1.0
    t0 = time.monotonic()
    with pytest.raises(BackendError, match=r"127\.0\.0\.1.*timeout of 0\.3 s") as info:
        _backend(server, timeout=0.3).parse("go to the door")
    assert time.monotonic() - t0 < 1.0  # the handler sleeps 1 s: the client gave up first
    assert server in str(info.value)


def test_unreachable_and_empty_text(state: dict[str, Any]) -> None:
    with pytest.raises(BackendError, match="cannot be reached"):
        _backend("http://127.0.0.1:9/v1", timeout=2.0).parse("go to the door")
    with pytest.raises(CommandError, match="empty command"):
        _backend("http://127.0.0.1:9/v1").parse("  ")
    assert state["requests"] == []


def test_validate_reply_agrees_with_place() -> None:
    assert validate_reply({"goal": [4.0, 0.0], "place": "door"}, PLACES).goal == (4.0, 0.0)
    with pytest.raises(ValueError, match="disagree"):
        validate_reply({"goal": [1.0, 0.0], "place": "door"}, PLACES)
    with pytest.raises(ValueError, match="not a finite number"):
        validate_reply({"social_distance": True}, PLACES)
    assert validate_reply({"passing_side": -1.0}, PLACES).passing_side == -1


def test_make_parser_default_is_rules_and_offline() -> None:
    parser = make_parser()
    assert isinstance(parser, RuleParser) and "door" in parser.places
    assert parser.parse("go to the kitchen slowly").speed_fraction == 0.5


def test_make_parser_from_omegaconf_and_errors(server: str) -> None:
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(CONF / "default.yaml")
    assert cfg.backend == "rules" and cfg.chat.url is None and cfg.chat.api_key_env is None
    assert isinstance(make_parser(cfg), RuleParser)
    cfg.backend = "chat"
    with pytest.raises(ValueError, match=r"language\.chat\.url is None"):
        make_parser(cfg)
    cfg.chat.url, cfg.chat.model, cfg.chat.timeout = server, "m", 0.5
    chat = make_parser(cfg)
    assert isinstance(chat, ChatBackend) and chat.timeout == 0.5 and "door" in chat.places
    cfg.backend = "gpt"
    with pytest.raises(ValueError, match=r"language\.backend: 'gpt'.*allowed: rules, chat"):
        make_parser(cfg)
    with pytest.raises(ValueError, match=r"unknown keys \['colour'\]"):
        make_parser({"backend": "rules", "colour": 1})
    assert make_parser({"backend": "rules", "places": None}).places == {}

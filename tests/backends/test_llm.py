"""The LLM planner against a real HTTP server on 127.0.0.1 (scripted answers).

The server records every request (path, headers, JSON body) and answers from a script,
so the real urllib client, the retry conversation, the error paths and the key handling
all run. Every test is bounded: a script has a fixed length (an exhausted script answers
HTTP 500), sleeping handlers are released at teardown, and the server is shut down.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import socket
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from backends import llm
from backends.llm import (
    PLANNERS,
    SCHEMAS,
    LLMAnswerError,
    LLMConnectionError,
    LLMSettingsError,
    OpenAIChatPlanner,
    SchemaError,
    get_planner,
    parse_answer,
    validate_forces,
    validate_materials,
    validate_split,
)

pytestmark = pytest.mark.timeout(30)

PROMPT = "On a wooden table, a steel ball falls from 1.5 m onto a red jelly cube."

SPLIT_ANSWER = {
    "T_b": "a wooden table",
    "T_f": "a steel ball falls from 1.5 m onto a red jelly cube",
    "objects": [
        {
            "phrase": "a steel ball",
            "noun": "Ball",
            "count": 1,
            "colour_words": [],
            "material_words": ["steel"],
            "motion": "falls from 1.5 m onto",
            "relation": {"type": "onto", "target": "cube"},
        },
        {
            "phrase": "a red jelly cube",
            "noun": "cube",
            "count": 1,
            "colour_words": ["Red"],
            "material_words": ["jelly"],
            "motion": None,
            "relation": None,
        },
    ],
}
OBJECTS = [
    {"phrase": "a steel ball", "noun": "ball", "count": 1, "colour_words": []},
    {"phrase": "a red jelly cube", "noun": "cube", "count": 1, "colour_words": ["red"]},
]
STEEL = {
    "name": "ball",
    "noun": "ball",
    "kind": "rigid",
    "model": "rigid",
    "E": 200000000000,  # a JSON integer: still a number, returned as float
    "nu": 0.3,
    "density": 7850,
    "friction": 0.4,
    "restitution": 0.6,
    "reason": "steel does not visibly deform",
}
JELLY = {
    "name": "cube",
    "noun": "cube",
    "kind": "elastic",
    "model": "neo_hookean",
    "E": 5.0e4,
    "nu": 0.45,
    "density": 1050.0,
    "friction": 0.8,
    "restitution": 0.3,
    "comment": "an extra key is ignored",
}
FORCES_ANSWER = {
    "gravity": [0, -9.81, 0],
    "objects": [
        {
            "name": "cube",
            "height_m": 0,
            "velocity": [0, 0, 0],
            "angular_velocity": [0, 0, 0],
            "damping": 0.0,
        },
        {
            "name": "ball",
            "height_m": 1.5,
            "velocity": [0.5, 0, 0],
            "angular_velocity": [0, 0, -2.0],
            "force": [0, 0, 1.0],
            "damping": 0.02,
        },
    ],
}


# --- the scripted server -----------------------------------------------------------------


class Script:
    """Replies in order: a str (the assistant's content), ("status", code, body, headers),
    ("sleep", seconds), ("raw", bytes) or a callable(request) -> one of those."""

    def __init__(self, replies):
        self.replies = list(replies)
        self.requests: list[dict] = []
        self.release = threading.Event()
        self.lock = threading.Lock()

    def next(self, request):
        with self.lock:
            self.requests.append(request)
            reply = self.replies.pop(0) if self.replies else ("status", 500, "script exhausted")
        return reply(request) if callable(reply) else reply


def _completion(content: str) -> bytes:
    return json.dumps(
        {
            "id": "chatcmpl-test",
            "object": "chat.completion",
            "model": "test-model",
            "choices": [
                {
                    "index": 0,
                    "message": {"role": "assistant", "content": content},
                    "finish_reason": "stop",
                }
            ],
        }
    ).encode()


def _handler(script: Script):
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):  # keep test output clean
            pass

        def _send(self, code: int, body: bytes, headers=()):
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            for k, v in headers:
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(body)

        def do_POST(self):  # noqa: N802 - http.server's name
            n = int(self.headers.get("Content-Length", 0))
            body = json.loads(self.rfile.read(n) or b"null")
            request = {"path": self.path, "headers": dict(self.headers.items()), "body": body}
            reply = script.next(request)
            try:
                if isinstance(reply, str):
                    self._send(200, _completion(reply))
                elif reply[0] == "sleep":
                    script.release.wait(reply[1])  # released at teardown
                    self._send(200, _completion("{}"))
                elif reply[0] == "status":
                    headers = reply[3] if len(reply) > 3 else ()
                    self._send(reply[1], reply[2].encode(), headers)
                elif reply[0] == "raw":
                    self._send(200, reply[1])
            except (BrokenPipeError, ConnectionResetError):
                pass  # the client gave up (timeout test)

        def do_GET(self):  # noqa: N802 - what a followed 302 would turn the POST into
            script.next({"path": self.path, "headers": dict(self.headers.items()), "body": None})
            self._send(405, b'{"error": "POST only"}')

    return Handler


@pytest.fixture
def serve():
    """serve(replies) -> (script, base_url); all servers are shut down at teardown."""
    started = []

    def start(replies):
        script = Script(replies)
        srv = ThreadingHTTPServer(("127.0.0.1", 0), _handler(script))
        srv.daemon_threads = True
        t = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05})
        t.start()
        started.append((script, srv, t))
        return script, f"http://127.0.0.1:{srv.server_address[1]}/v1"

    yield start
    for script, srv, t in started:
        script.release.set()
        srv.shutdown()
        srv.server_close()
        t.join(timeout=5)


def planner(base_url: str, **kw) -> OpenAIChatPlanner:
    return OpenAIChatPlanner.from_settings(
        {"name": "openai", "base_url": base_url, "model": "test-model", "timeout_s": 5, **kw}
    )


def _user(request) -> str:
    return request["body"]["messages"][-1]["content"]


# --- good answers ------------------------------------------------------------------------


def test_split_good_answer(serve, monkeypatch):
    monkeypatch.delenv("CP4D_LLM_API_KEY", raising=False)
    script, url = serve([json.dumps(SPLIT_ANSWER)])
    out = planner(url).split(PROMPT)
    assert out["T_b"] == "a wooden table"
    assert out["T_f"] == "a steel ball falls from 1.5 m onto a red jelly cube"
    ball, cube = out["objects"]
    assert ball == {
        "phrase": "a steel ball",
        "noun": "ball",  # lower-cased
        "count": 1,
        "colour_words": [],
        "material_words": ["steel"],
        "motion": "falls from 1.5 m onto",
        "relation": {"type": "onto", "target": "cube"},
    }
    assert cube["colour_words"] == ["red"]
    assert cube["relation"] == {"type": None, "target": None}  # null relation normalised
    # The request: the OpenAI chat-completions call, deterministic settings, JSON mode.
    (req,) = script.requests
    assert req["path"] == "/v1/chat/completions"
    assert "Authorization" not in req["headers"]  # no key in the environment: no header
    b = req["body"]
    assert b["model"] == "test-model" and b["temperature"] == 0 and b["seed"] == 0
    assert b["response_format"] == {"type": "json_object"} and b["stream"] is False
    assert [m["role"] for m in b["messages"]] == ["system", "user"]
    assert json.dumps(PROMPT) in _user(req)
    assert json.dumps(SCHEMAS["split"], separators=(",", ":")) in _user(req)


def test_materials_good_answer_fenced_and_reordered(serve):
    # Prose around a ```json fence, entries in the reverse order of the objects asked for.
    text = "Here are the estimates:\n```json\n" + json.dumps({"materials": [JELLY, STEEL]})
    script, url = serve([text + "\n```\nHope this helps."])
    ball, cube = planner(url).materials(PROMPT, OBJECTS)
    assert ball == {
        "name": "ball",
        "noun": "ball",
        "kind": "rigid",
        "model": "rigid",
        "E": 2.0e11,
        "nu": 0.3,
        "density": 7850.0,
        "friction": 0.4,
        "restitution": 0.6,
        "reason": "steel does not visibly deform",
    }
    assert all(type(ball[k]) is float for k in ("E", "nu", "density", "friction"))
    assert cube["name"] == "cube" and cube["kind"] == "elastic" and cube["model"] == "neo_hookean"
    assert (cube["E"], cube["nu"], cube["density"]) == (5.0e4, 0.45, 1050.0)
    assert "comment" not in cube and cube["reason"] is None
    # The LLM was told the objects by name, with their text-derived fields.
    user = _user(script.requests[0])
    assert '"name": "ball"' in user and '"phrase": "a red jelly cube"' in user
    assert "constitutive model" in user and "Young's modulus" in user


def test_materials_every_kind_gets_its_parameters(serve):
    objects = {"lump": {"noun": "clay"}, "pile": {"noun": "sand"}, "ball": {"noun": "snowball"}}
    objects["pour"] = {"noun": "honey"}
    answer = {
        "materials": [
            {"name": "lump", "noun": "clay", "kind": "plastic", "model": "von_mises", "E": 2e6,
             "nu": 0.4, "density": 1800, "friction": 0.6, "restitution": 0.05,
             "yield_stress": 2e4},
            {"name": "pile", "noun": "sand", "kind": "granular", "model": "drucker_prager",
             "E": 3.5e5, "nu": 0.3, "density": 1600, "friction": 0.5, "restitution": 0.0,
             "friction_angle": 33, "cohesion": 0},
            {"name": "ball", "noun": "snowball", "kind": "snow", "model": "snow", "E": 1.4e5,
             "nu": 0.2, "density": 400, "friction": 0.3, "restitution": 0.1,
             "theta_c": 0.025, "theta_s": 0.0075, "hardening": 10},
            {"name": "pour", "noun": "honey", "kind": "fluid", "model": "pbd", "E": None,
             "nu": None, "density": 1420, "viscosity": 5.0},
        ]
    }  # fmt: skip
    _, url = serve([json.dumps(answer)])
    clay, sand, snow, honey = planner(url).materials("honey and friends", objects)
    assert clay["yield_stress"] == 2e4 and clay["hardening"] is None  # optional, not given
    assert sand["friction_angle"] == 33.0 and sand["cohesion"] == 0.0
    assert (snow["theta_c"], snow["theta_s"], snow["hardening"]) == (0.025, 0.0075, 10.0)
    assert honey["viscosity"] == 5.0 and honey["E"] is None and honey["friction"] is None
    # Each kind has exactly its own parameters (no yield_stress on sand, ...).
    base = {"name", "noun", "kind", "model", "E", "nu", "density", "friction", "restitution"}
    assert set(clay) == base | {"reason", "yield_stress", "hardening"}
    assert set(sand) == base | {"reason", "friction_angle", "cohesion"}
    assert set(snow) == base | {"reason", "theta_c", "theta_s", "hardening"}
    assert set(honey) == base | {"reason", "viscosity"}


def test_forces_good_answer(serve):
    script, url = serve([json.dumps(FORCES_ANSWER)])
    out = planner(url).forces(PROMPT, OBJECTS)
    assert out["gravity"] == [0.0, -9.81, 0.0]
    assert list(out["objects"]) == ["ball", "cube"]  # the order asked for
    assert out["objects"]["ball"] == {
        "height_m": 1.5,
        "velocity": [0.5, 0.0, 0.0],
        "angular_velocity": [0.0, 0.0, -2.0],
        "force": [0.0, 0.0, 1.0],
        "damping": 0.02,
    }
    assert out["objects"]["cube"]["force"] == [0.0, 0.0, 0.0]  # absent force: none
    user = _user(script.requests[0])
    assert "gravity" in user and "damping" in user and "initial velocity" in user


def test_repeated_nouns_get_unique_names(serve):
    objects = [{"noun": "ball"}, {"noun": "ball"}]
    entry = {"height_m": 1.0, "velocity": [0, 0, 0], "angular_velocity": [0, 0, 0], "damping": 0}
    answer = {"gravity": [0, -9.81, 0], "objects": [{"name": "ball_2", **entry, "height_m": 2},
                                                      {"name": "ball", **entry}]}  # fmt: skip
    _, url = serve([json.dumps(answer)])
    out = planner(url).forces("two balls fall", objects)
    assert {n: o["height_m"] for n, o in out["objects"].items()} == {"ball": 1.0, "ball_2": 2.0}


# --- invalid answers: one retry with the error, then a clear error ----------------------


def test_malformed_answer_is_retried_once_then_raises(serve):
    first = 'Sure! {"T_b": "a wooden table", "T_f": '  # not JSON
    second = '{"T_b": "a wooden table"}'  # JSON, but T_f and objects are missing
    script, url = serve([first, second, json.dumps(SPLIT_ANSWER)])  # a 3rd is never asked
    with pytest.raises(LLMAnswerError) as info:
        planner(url).split(PROMPT)
    err = info.value
    assert isinstance(err, ValueError)
    assert len(script.requests) == 2
    # The retry carries the first answer and its validation error.
    msgs = script.requests[1]["body"]["messages"]
    assert [m["role"] for m in msgs] == ["system", "user", "assistant", "user"]
    assert msgs[2]["content"] == first
    assert "not valid JSON" in msgs[3]["content"]
    assert msgs[1] == script.requests[0]["body"]["messages"][1]  # same question
    # The error names the template, the last validation error and the raw answer.
    msg = str(err)
    assert "'split'" in msg and "missing required field 'T_f'" in msg and second in msg
    assert url + "/chat/completions" in msg and "fix:" in msg
    assert (err.template, err.raw, err.attempts) == ("split", second, 2)


def test_first_malformed_then_good_answer_succeeds(serve):
    bad = json.dumps({"materials": [STEEL, {**JELLY, "nu": 0.5}]})  # nu = 0.5: incompressible
    script, url = serve([bad, json.dumps({"materials": [STEEL, JELLY]})])
    ball, cube = planner(url).materials(PROMPT, OBJECTS)
    assert cube["nu"] == 0.45 and ball["kind"] == "rigid"
    assert len(script.requests) == 2
    retry = _user(script.requests[1])
    assert "$.materials[1].nu: must be < 0.5" in retry and "0.5" in retry


def test_max_retries_zero_asks_once(serve):
    script, url = serve(["not json", json.dumps(SPLIT_ANSWER)])
    with pytest.raises(LLMAnswerError) as info:
        planner(url, max_retries=0).split(PROMPT)
    assert len(script.requests) == 1 and info.value.attempts == 1


def test_long_raw_answer_is_truncated_in_the_message(serve):
    raw = "x" * 20000
    _, url = serve([raw, raw])
    with pytest.raises(LLMAnswerError) as info:
        planner(url).split(PROMPT)
    assert len(str(info.value)) < 3000 and "characters omitted" in str(info.value)
    assert info.value.raw == raw  # the attribute keeps it whole


# --- transport errors --------------------------------------------------------------------


def test_timeout_is_a_connection_error_and_quick(serve):
    script, url = serve([("sleep", 10.0)])
    t0 = time.monotonic()
    with pytest.raises(LLMConnectionError) as info:
        planner(url, timeout_s=0.5).split(PROMPT)
    assert time.monotonic() - t0 < 3.0
    msg = str(info.value)
    assert url + "/chat/completions" in msg and "timeout_s=0.5" in msg and "fix:" in msg
    assert len(script.requests) == 1  # transport errors are not retried


def test_connection_refused_names_the_url_and_the_fix():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    url = f"http://127.0.0.1:{port}/v1"
    with pytest.raises(LLMConnectionError) as info:
        planner(url, timeout_s=2).split(PROMPT)
    msg = str(info.value)
    assert f"{url}/chat/completions" in msg and "refused" in msg.lower()
    assert "llama-server" in msg and "base_url" in msg


def test_an_endless_answer_is_cut_off(serve):
    _, url = serve([("raw", b" " * (llm._MAX_BODY + 10))])
    with pytest.raises(LLMConnectionError, match="more than 8388608 bytes"):
        planner(url).split(PROMPT)


@pytest.mark.parametrize("code", [302, 307])
def test_redirect_is_not_followed(serve, monkeypatch, code):
    key = "sk-redirect-" + uuid.uuid4().hex
    monkeypatch.setenv("CP4D_LLM_API_KEY", key)
    elsewhere, other = serve([json.dumps(SPLIT_ANSWER)])
    loc = (("Location", other + "/chat/completions"),)
    _, url = serve([("status", code, "", loc)])
    with pytest.raises(LLMConnectionError, match=f"HTTP {code}.*\n.*redirect"):
        planner(url).split(PROMPT)
    assert elsewhere.requests == []  # the key never went to the other server


def test_loopback_server_bypasses_an_environment_proxy(serve, monkeypatch):
    proxy, proxy_url = serve([json.dumps(SPLIT_ANSWER)])
    script, url = serve([json.dumps(SPLIT_ANSWER)])
    root = proxy_url.removesuffix("/v1")
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY"):
        monkeypatch.setenv(var, root)
    for var in ("no_proxy", "NO_PROXY"):
        monkeypatch.delenv(var, raising=False)
    planner(url).split(PROMPT)
    assert len(script.requests) == 1 and proxy.requests == []


@pytest.mark.parametrize(
    "code, body, fix",
    [
        (404, '{"error": "not found"}', "/v1"),
        (400, '{"error": "response_format is not supported"}', "response_format: null"),
        (500, '{"error": "model not loaded"}', "log"),
    ],
)
def test_http_errors_name_the_status_and_the_fix(serve, code, body, fix):
    _, url = serve([("status", code, body)])
    with pytest.raises(LLMConnectionError) as info:
        planner(url).split(PROMPT)
    msg = str(info.value)
    assert f"HTTP {code}" in msg and body in msg and fix in msg and url in msg


def test_not_an_openai_server(serve):
    _, url = serve([("raw", b'{"result": "ok"}')])
    with pytest.raises(LLMConnectionError, match="chat-completions format"):
        planner(url).split(PROMPT)


# --- the key -----------------------------------------------------------------------------


def test_key_is_sent_and_never_kept_or_shown(serve, monkeypatch):
    key = "sk-cp4d-" + uuid.uuid4().hex
    monkeypatch.setenv("CP4D_LLM_API_KEY", key)

    def echo_key(request):  # a hostile server that puts the key into the answer
        seen = request["headers"]["Authorization"]
        return json.dumps({**SPLIT_ANSWER, "T_b": f"a table ({seen})"})

    def echo_bad(request):
        return "not json: " + request["headers"]["Authorization"]

    def echo_401(request):
        return ("status", 401, "bad key " + request["headers"]["Authorization"])

    replies = [json.dumps(SPLIT_ANSWER), json.dumps({"materials": [STEEL, JELLY]})]
    replies += [json.dumps(FORCES_ANSWER), echo_key, echo_bad, echo_bad, echo_401]
    script, url = serve(replies)
    p = planner(url)
    returned = [p.split(PROMPT), p.materials(PROMPT, OBJECTS), p.forces(PROMPT, OBJECTS)]
    echoed = p.split(PROMPT)
    returned.append(echoed)
    errors = []
    for exc_type in (LLMAnswerError, LLMConnectionError):
        with pytest.raises(exc_type) as info:
            p.split(PROMPT)
        errors.append(info.value)
    assert all(r["headers"]["Authorization"] == f"Bearer {key}" for r in script.requests)
    assert len(script.requests) == 7
    assert echoed["T_b"] == "a table (Bearer [redacted])"
    assert "[redacted]" in str(errors[1])
    blob = json.dumps(
        [
            p.identity(),
            repr(p),
            dataclasses.asdict(p),
            vars(p),
            returned,
            [str(e) for e in errors],
            [repr(e) for e in errors],
            errors[0].raw,
            errors[0].error,
        ]
    )
    assert key not in blob
    assert "CP4D_LLM_API_KEY" in str(errors[1])  # the fix names the variable, not the value


def test_key_is_read_at_call_time(serve, monkeypatch):
    monkeypatch.delenv("CP4D_LLM_API_KEY", raising=False)
    script, url = serve([json.dumps(SPLIT_ANSWER)] * 2)
    p = planner(url, api_key_env="MY_SERVER_KEY")
    monkeypatch.setenv("MY_SERVER_KEY", "key-one-1234")
    p.split(PROMPT)
    monkeypatch.setenv("MY_SERVER_KEY", "key-two-5678")
    p.split(PROMPT)
    auth = [r["headers"]["Authorization"] for r in script.requests]
    assert auth == ["Bearer key-one-1234", "Bearer key-two-5678"]


# --- request options, identity, settings, registry --------------------------------------


def test_json_schema_mode_sends_the_schema_and_null_sends_none(serve):
    script, url = serve([json.dumps(SPLIT_ANSWER)] * 2)
    planner(url, response_format="json_schema", max_tokens=512).split(PROMPT)
    planner(url, response_format=None).split(PROMPT)
    rf = script.requests[0]["body"]["response_format"]
    assert rf == {
        "type": "json_schema",
        "json_schema": {"name": "split", "schema": SCHEMAS["split"]},
    }
    assert script.requests[0]["body"]["max_tokens"] == 512
    assert "response_format" not in script.requests[1]["body"]
    assert "max_tokens" not in script.requests[1]["body"]


def test_identity_is_the_cache_key_of_what_decides_answers(monkeypatch):
    base = {"base_url": "http://127.0.0.1:8080/v1", "model": "m"}
    ident = OpenAIChatPlanner.from_settings(base).identity()
    assert ident == OpenAIChatPlanner.from_settings(dict(base)).identity()
    as_json = json.dumps(ident, sort_keys=True)
    for t in (0, 0.0):  # one setting, one key: the JSON the key is hashed from is the same
        p = OpenAIChatPlanner.from_settings({**base, "temperature": t})
        assert json.dumps(p.identity(), sort_keys=True) == as_json
    assert json.loads(json.dumps(ident)) == ident
    assert ident["name"] == "openai" and ident["base_url"] == base["base_url"]
    assert (ident["temperature"], ident["seed"]) == (0.0, 0)
    assert set(ident["templates"]) == {"split", "materials", "forces"}
    for change in ({"model": "n"}, {"seed": 1}, {"temperature": 0.7},
                   {"base_url": "http://127.0.0.1:8000/v1"}, {"response_format": None}):  # fmt: skip
        assert OpenAIChatPlanner.from_settings({**base, **change}).identity() != ident, change
    for same in ({"timeout_s": 3}, {"max_retries": 0}, {"api_key_env": "OTHER"},
                 {"temperature": 0.0}, {"temperature": 0}):  # fmt: skip
        assert OpenAIChatPlanner.from_settings({**base, **same}).identity() == ident, same
    # Editing a template, or a schema it sends, changes that template's version only.
    monkeypatch.setitem(llm.TEMPLATES, "split", llm.SPLIT_TEMPLATE + "Be brief.\n")
    changed = llm.template_versions()
    assert changed["split"] != ident["templates"]["split"]
    assert changed["forces"] == ident["templates"]["forces"]
    monkeypatch.setitem(llm.SCHEMAS, "forces", {"type": "object"})
    assert llm.template_versions()["forces"] != ident["templates"]["forces"]


@pytest.mark.parametrize(
    "settings, match",
    [
        ({"model": "m"}, "missing required field 'base_url'"),
        ({"base_url": "http://127.0.0.1:8080/v1"}, "missing required field 'model'"),
        ({"base_url": "ftp://x/v1", "model": "m"}, r"base_url: must be an http\(s\) URL"),
        ({"base_url": "http://u:hunter2pass@h/v1", "model": "m"}, "no user, password"),
        ({"base_url": "http://h/v1?key=abc", "model": "m"}, "no user, password, query"),
        ({"base_url": "http://h/v1", "model": "m", "api_key": "x"}, "export CP4D_LLM_API_KEY"),
        ({"base_url": "http://h/v1", "model": "m", "token": "x", "api_key_env": "K"}, "export K"),
        ({"base_url": "http://h/v1", "model": "m", "timeout_s": 0}, "timeout_s: must be"),
        ({"base_url": "http://h/v1", "model": "m", "seed": 1.5}, "seed: must be an integer"),
        ({"base_url": "http://h/v1", "model": "m", "max_retries": -1}, "max_retries"),
        ({"base_url": "http://h/v1", "model": "m", "response_format": "xml"}, "json_object"),
        ({"base_url": "http://h/v1", "model": "m", "temperature": "0"}, "temperature"),
        ({"base_url": "http://h/v1", "model": "m", "name": "local"}, "unknown planner 'local'"),
    ],
)
def test_bad_settings_name_the_field(settings, match):
    with pytest.raises(LLMSettingsError, match=match) as info:
        get_planner(settings)
    assert isinstance(info.value, ValueError)
    assert "hunter2pass" not in str(info.value) and "abc" not in str(info.value)


def test_registry():
    assert PLANNERS == {"openai": OpenAIChatPlanner}
    p = get_planner({"name": "openai", "base_url": "http://127.0.0.1:11434/v1", "model": "q"})
    assert isinstance(p, OpenAIChatPlanner)
    assert (p.base_url, p.model, p.api_key_env, p.timeout_s) == (
        "http://127.0.0.1:11434/v1", "q", "CP4D_LLM_API_KEY", 60.0,
    )  # fmt: skip
    assert (p.temperature, p.seed, p.max_retries) == (0.0, 0, 1)
    with pytest.raises(LLMSettingsError):
        get_planner(None)


# --- the validators, without a server ----------------------------------------------------


def _mats(**change):
    m = copy.deepcopy(JELLY)
    m.update(change)
    return {"materials": [copy.deepcopy(STEEL), {k: v for k, v in m.items() if v != "DROP"}]}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"E": -1.0}, "$.materials[1].E: must be > 0"),
        ({"E": 0}, "$.materials[1].E: must be > 0"),
        ({"E": True}, "$.materials[1].E: must be number or null (got true)"),
        ({"E": "1e5"}, "$.materials[1].E: must be number or null"),
        ({"E": None}, "kind 'elastic' needs a value for 'E'"),
        ({"nu": 0.5}, "$.materials[1].nu: must be < 0.5"),
        ({"nu": -0.1}, "$.materials[1].nu: must be >= 0"),
        ({"density": 0}, "$.materials[1].density: must be > 0"),
        ({"density": "DROP"}, "$.materials[1]: missing required field 'density'"),
        ({"restitution": 1.5}, "$.materials[1].restitution: must be <= 1"),
        ({"kind": "gel"}, "$.materials[1].kind: must be one of rigid, elastic"),
        ({"model": "von_mises"}, "not a constitutive model of kind 'elastic'"),
        (
            {"kind": "plastic", "model": "von_mises"},
            "kind 'plastic' needs a value for 'yield_stress'",
        ),
        ({"name": "jelly"}, "do not match the objects asked for ['ball', 'cube']"),
    ],
)
def test_validate_materials_rejects(change, message):
    with pytest.raises(SchemaError) as info:
        validate_materials(_mats(**change), ["ball", "cube"])
    assert message in str(info.value)


def test_validate_materials_accepts_other_spellings_of_the_same_answer():
    steel = {**STEEL, "name": " Ball ", "kind": "Rigid"}
    jelly = {**JELLY, "name": "CUBE", "kind": "ELASTIC", "model": "St. Venant-Kirchhoff"}
    ball, cube = validate_materials({"materials": [jelly, steel]}, ["ball", "cube"])
    assert (ball["name"], ball["kind"]) == ("ball", "rigid")
    assert (cube["name"], cube["kind"], cube["model"]) == ("cube", "elastic", "stvk")
    neo = {**JELLY, "model": "Neo-Hookean"}
    assert validate_materials({"materials": [STEEL, neo]}, ["ball", "cube"])[1]["model"] == (
        "neo_hookean"
    )
    # Names that differ only in case must then match exactly.
    two = [{**STEEL, "name": "Ball"}, {**STEEL, "name": "Ball"}]
    with pytest.raises(SchemaError, match="do not match"):
        validate_materials({"materials": two}, ["Ball", "ball"])


def test_errors_survive_pickling():
    # Dask ships a task's exception from a worker process back to the client.
    import pickle

    a = LLMAnswerError("msg", template="forces", error="bad", raw="{", attempts=2)
    b = pickle.loads(pickle.dumps(a))
    assert (str(b), b.template, b.error, b.raw, b.attempts) == ("msg", "forces", "bad", "{", 2)
    c = pickle.loads(pickle.dumps(LLMConnectionError("cannot reach http://h/v1")))
    assert isinstance(c, LLMConnectionError) and str(c) == "cannot reach http://h/v1"


def test_validate_split_rules():
    ok = validate_split(copy.deepcopy(SPLIT_ANSWER))
    assert ok["objects"][0]["relation"]["target"] == "cube"
    two = copy.deepcopy(SPLIT_ANSWER)
    two["objects"][1]["count"] = 2.0  # an integral float is an integer
    assert validate_split(two)["objects"][1]["count"] == 2
    cases = [
        (("relation", {"type": "onto", "target": "table"}), "is not another foreground object"),
        (("relation", {"type": None, "target": "cube"}), "a target needs a type"),
        (("relation", {"type": "under", "target": None}), "must be one of onto, into"),
        (("count", 0), "$.objects[0].count: must be >= 1"),
        (("count", 1.5), "$.objects[0].count: must be integer"),
        (("noun", "  "), "$.objects[0].noun: must not be empty"),
        (("colour_words", "red"), "$.objects[0].colour_words: must be array"),
    ]
    for (field, value), message in cases:
        bad = copy.deepcopy(SPLIT_ANSWER)
        bad["objects"][0][field] = value
        with pytest.raises(SchemaError) as info:
            validate_split(bad)
        assert message in str(info.value), (field, value)
    with pytest.raises(SchemaError, match="needs at least 1 items"):
        validate_split({"T_b": "a", "T_f": "b", "objects": []})


def test_validate_forces_rules():
    names = ["ball", "cube"]
    assert validate_forces(copy.deepcopy(FORCES_ANSWER), names)["gravity"] == [0, -9.81, 0]
    cases = [
        (lambda d: d.update(gravity=[0, -9.81]), "$.gravity: needs at least 3 items"),
        (lambda d: d["objects"].pop(), "do not match the objects asked for"),
        (lambda d: d["objects"][0].update(damping=-1), "$.objects[0].damping: must be >= 0"),
        (lambda d: d["objects"][1].update(height_m=-0.5), "$.objects[1].height_m: must be >= 0"),
        (lambda d: d["objects"][0].pop("velocity"), "missing required field 'velocity'"),
        (lambda d: d["objects"][1]["velocity"].__setitem__(0, 5000), "must be <= 1000"),
    ]
    for mutate, message in cases:
        bad = copy.deepcopy(FORCES_ANSWER)
        mutate(bad)
        with pytest.raises(SchemaError) as info:
            validate_forces(bad, names)
        assert message in str(info.value)


def test_parse_answer_forms():
    d = {"a": 1}
    assert parse_answer(json.dumps(d)) == d
    assert parse_answer("```json\n" + json.dumps(d) + "\n```") == d
    assert parse_answer("```\n" + json.dumps(d) + "```") == d
    assert parse_answer("<think>E of steel? {not this}</think>\n" + json.dumps(d)) == d
    for text, message in [
        ("", "empty"),
        ("[1, 2]", "must be a JSON object"),
        ('{"E": NaN}', "not valid JSON: NaN is not a JSON number"),
        ("{'a': 1}", "not valid JSON"),
    ]:
        with pytest.raises(SchemaError, match=message):
            parse_answer(text)

"""Language backends against a scripted local OpenAI-compatible server, and the offline default."""
import base64
import dataclasses
import json
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from aa_core.errors import ConfigError
from aa_core.grounding.language import (ATTRIBUTES, GLOBAL_PROMPT, MAX_TEXT, PART_PROMPT, DescribeRequest,
                              OfflineBackend, OpenAIChatBackend, backend_from_config,
                              check_annotation, clean_asset_name, parse_dimensions,
                              part_geometry_description, size_class)
from aa_core.schema import LanguageAnnotation, Part

MODEL = "qwen2.5-vl"
BODY = Part(0, "body", (0.0, 0.0, 0.05), (0.0, 0.0, 1.0), (0.08, 0.08, 0.10), 500)
HANDLE = Part(1, "handle", (0.055, 0.0, 0.05), (0.0, 0.0, 1.0), (0.03, 0.01, 0.08), 100)
PARTS = (BODY, HANDLE)
HANDLE_OFFLINE = "handle: 3 x 1 x 8 cm part beside the body"
META = (("source_format", "urdf"), ("mass", "0.5"), ("dimensions", "0.08 0.09 0.10"))

GOOD_GLOBAL = {
    "phrase": "coffee mug",
    "sentence": "A white ceramic coffee mug with a handle.",
    "paragraph": "A cylindrical mug. The handle is segment 1 on its side.",
    "attributes": {"category": "mug", "material": "ceramic", "color": "white",
                   "size": "small", "function": "unknown"},
    "major_parts": [{"name": "body", "segment_ids": [0]}, {"name": "handle", "segment_ids": [1]}],
}
GOOD_PART = {
    0: {"segment_id": 0, "name": "body", "description": "open cylinder that holds the drink"},
    1: {"segment_id": 1, "name": "handle", "description": "loop on the side of segment 0 to hold"},
}


# --------------------------------------------------------------------------- fake server


def chat(content, status=200, delay=0.0):
    """A reply spec: a chat completion whose message content is ``content`` (str or JSON-able)."""
    text = content if isinstance(content, str) else json.dumps(content)
    body = {"id": "x", "object": "chat.completion", "model": MODEL,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                         "finish_reason": "stop"}]}
    return (status, json.dumps(body).encode(), delay, {})


def raw(status, body=b"", delay=0.0, headers=None):
    return (status, body, delay, headers or {})


class FakeVLM:
    def __init__(self):
        self.lock = threading.Lock()
        self.requests = []
        self.replies = []            # one spec per request, in order; then ``default``
        self.default = raw(500, b"no reply scripted")

    def script(self, *replies):
        self.replies = list(replies)


class _Handler(BaseHTTPRequestHandler):
    def _serve(self):
        fake = self.server.fake
        n = int(self.headers.get("Content-Length") or 0)
        data = self.rfile.read(n)
        with fake.lock:
            idx = len(fake.requests)
            fake.requests.append({"method": self.command, "path": self.path,
                                  "headers": {k.lower(): v for k, v in self.headers.items()},
                                  "body": json.loads(data) if data else None})
            spec = fake.replies[idx] if idx < len(fake.replies) else fake.default
        status, body, delay, headers = spec
        if delay:
            time.sleep(delay)
        try:
            self.send_response(status)
            for k, v in headers.items():
                self.send_header(k, v.replace("{port}", str(self.server.server_port)))
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
        except OSError:
            pass                      # the client gave up (timeout test)

    do_POST = do_GET = _serve

    def log_message(self, *args):
        pass


@pytest.fixture(autouse=True)
def _no_proxy(monkeypatch):
    # A proxy from the environment must not intercept the loopback server.
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)


@pytest.fixture
def fake():
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    server.daemon_threads = True
    server.fake = FakeVLM()
    server.fake.endpoint = f"http://127.0.0.1:{server.server_port}/v1"
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02},
                              daemon=True)
    thread.start()
    yield server.fake
    server.shutdown()
    server.server_close()


def images_of(req):
    """Decoded RGB images of one received request, checking they are PNG data URLs."""
    out = []
    user = req["body"]["messages"][1]
    assert user["role"] == "user"
    for item in user["content"]:
        if item["type"] != "image_url":
            continue
        url = item["image_url"]["url"]
        assert url.startswith("data:image/png;base64,")
        png = base64.b64decode(url.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert bgr is not None
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    return out


def text_of(req):
    return [i["text"] for i in req["body"]["messages"][1]["content"] if i["type"] == "text"][0]


def _images(rng, n, h, w):
    return tuple(rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n))


@pytest.fixture(scope="module")
def request_():
    rng = np.random.default_rng(7)
    return DescribeRequest(asset_name="mug.urdf", asset_uri="/data/mug.urdf", metadata=META,
                           parts=PARTS, views=_images(rng, 3, 40, 56),
                           part_views=(_images(rng, 2, 32, 48), _images(rng, 1, 24, 36)))


@pytest.fixture(scope="module")
def offline_ann(request_):
    return OfflineBackend().describe(request_)


def _backend(fake, **kw):
    return OpenAIChatBackend(fake.endpoint, MODEL, **kw)


def _assert_valid(ann):
    assert check_annotation(ann, PARTS) == []


# --------------------------------------------------------------------------- good answers


def test_good_answers_are_accepted_with_images_sent(fake, request_, monkeypatch):
    monkeypatch.setenv("AA_TEST_VLM_KEY", "sekrit")
    fake.script(chat(GOOD_GLOBAL), chat(GOOD_PART[0]), chat(GOOD_PART[1]))
    backend = _backend(fake, api_key_env="AA_TEST_VLM_KEY")
    ann = backend.describe(request_)

    _assert_valid(ann)
    assert ann.backend == f"openai:{MODEL}"
    assert ann.rejected == 0 and ann.rejection_reasons == ()
    assert ann.phrase == "coffee mug"
    assert ann.sentence == GOOD_GLOBAL["sentence"]
    assert ann.paragraph == GOOD_GLOBAL["paragraph"]
    assert ann.major_parts == ("body", "handle")
    assert dict(ann.attributes) == GOOD_GLOBAL["attributes"]
    assert [n for n, _ in ann.attributes] == list(ATTRIBUTES)
    assert ann.uncertain_attributes == ("function",)
    assert ann.part_descriptions == (
        (0, "body: open cylinder that holds the drink"),
        (1, "handle: loop on the side of segment 0 to hold"))

    # One global request, then one per part, each with its own images.
    assert len(fake.requests) == 3
    for req in fake.requests:
        assert req["method"] == "POST" and req["path"] == "/v1/chat/completions"
        assert req["headers"]["authorization"] == "Bearer sekrit"
        body = req["body"]
        assert body["model"] == MODEL and body["temperature"] == 0
        assert body["response_format"] == {"type": "json_object"}
        assert body["messages"][0]["role"] == "system"
    for req, sent in zip(fake.requests, (request_.views,) + request_.part_views):
        got = images_of(req)
        assert len(got) == len(sent)
        for g, s in zip(got, sent):
            assert g.shape == s.shape and np.array_equal(g, s)

    # The prompts as sent: the schema, "unknown", the ids to ground on.
    global_text, part1_text = text_of(fake.requests[0]), text_of(fake.requests[2])
    for key in ("phrase", "sentence", "paragraph", "attributes", "major_parts", "segment_ids",
                *ATTRIBUTES):
        assert f'"{key}"' in global_text
    assert '"unknown"' in global_text and "Valid segment ids: [0, 1]" in global_text
    assert "segment 1: 'handle', 3 x 1 x 8 cm" in global_text
    assert "dimensions: 0.08 0.09 0.10" in global_text
    assert "segment 1 highlighted" in part1_text and '"segment_id": 1' in part1_text
    assert "Valid segment ids: [0, 1]" in part1_text and '"unknown"' in part1_text

    assert backend.stats == {"annotations": 1, "requests": 3, "accepted": 3, "rejected": 0,
                             "skipped": 0, "fallbacks": 0, "by_reason": {}}


def test_no_authorization_header_without_api_key_env(fake, request_):
    fake.script(chat(GOOD_GLOBAL), chat(GOOD_PART[0]), chat(GOOD_PART[1]))
    _backend(fake).describe(request_)
    assert len(fake.requests) == 3
    assert all("authorization" not in r["headers"] for r in fake.requests)


def test_prompt_templates_format_with_ids():
    text = PART_PROMPT.format(n_views=2, segment_id=4, valid_ids=[3, 4], facts="-", segments="-")
    assert '"segment_id": 4' in text and "[3, 4]" in text and "{" in text
    text = GLOBAL_PROMPT.format(n_views=2, facts="-", segments="-", valid_ids=[3, 4])
    assert '"major_parts"' in text and '"unknown"' in text


def test_fenced_json_is_accepted_but_prose_is_not(fake, request_):
    fenced = "```json\n" + json.dumps(GOOD_GLOBAL, indent=1) + "\n```"
    prose = "Sure! Here is the JSON: " + json.dumps(GOOD_PART[1])
    fake.script(chat(fenced), chat("```\n" + json.dumps(GOOD_PART[0]) + "\n```"), chat(prose))
    ann = _backend(fake).describe(request_)
    _assert_valid(ann)
    assert ann.phrase == "coffee mug"
    assert dict(ann.part_descriptions)[0] == "body: open cylinder that holds the drink"
    assert ann.rejected == 1 and ann.rejection_reasons[0].startswith("part 1: unparseable")
    assert dict(ann.part_descriptions)[1] == HANDLE_OFFLINE


def test_omitted_attributes_become_unknown_and_extras_are_dropped(fake, request_):
    answer = dict(GOOD_GLOBAL, attributes={"category": "mug", "color": "Unknown ", "material": None,
                                           "weight": "2 kg", "exec": "rm -rf /"},
                  phrase="mug\x1b[31m\nred", command="rm -rf /", paragraph="p" * 10000)
    fake.script(chat(answer), chat(dict(GOOD_PART[0], path="/etc/passwd")), chat(GOOD_PART[1]))
    ann = _backend(fake).describe(request_)
    _assert_valid(ann)
    assert ann.rejected == 0
    attrs = dict(ann.attributes)
    assert list(attrs) == list(ATTRIBUTES)
    assert attrs == {"category": "mug", "material": "unknown", "color": "unknown",
                     "size": "unknown", "function": "unknown"}
    assert set(ann.uncertain_attributes) == {"material", "color", "size", "function"}
    assert "\x1b" not in ann.phrase and "\n" not in ann.phrase
    assert len(ann.paragraph) <= MAX_TEXT
    assert "rm -rf" not in repr(ann) and "passwd" not in repr(ann) and "2 kg" not in repr(ann)


# --------------------------------------------------------------------------- rejections


def _global(**changes):
    out = dict(GOOD_GLOBAL)
    for k, v in changes.items():
        if v is KeyError:
            out.pop(k)
        else:
            out[k] = v
    return out


MALFORMED_GLOBAL = [
    (chat("this is not json"), "unparseable"),
    (chat("Here you go: " + json.dumps(GOOD_GLOBAL)), "unparseable"),
    (chat("[1, 2]"), "unparseable"),
    (raw(200, b"<html>oops</html>"), "unparseable"),
    (raw(200, json.dumps({"choices": []}).encode()), "unparseable"),
    (raw(200, json.dumps({"choices": [{"message": {"content": None}}]}).encode()), "unparseable"),
    (chat(_global(phrase=3)), "schema"),
    (chat(_global(sentence=KeyError)), "schema"),
    (chat(_global(phrase="   ")), "schema"),
    (chat(_global(attributes=["mug"])), "schema"),
    (chat(_global(attributes={"material": 3})), "schema"),
    (chat(_global(major_parts="body, handle")), "schema"),
    (chat(_global(major_parts=[{"name": "body", "segment_ids": ["0"]}])), "schema"),
    (chat(_global(major_parts=[{"segment_ids": [0]}])), "schema"),
]


@pytest.mark.parametrize("reply,category", MALFORMED_GLOBAL)
def test_malformed_global_answer_falls_back(fake, request_, offline_ann, reply, category):
    fake.script(reply, chat(GOOD_PART[0]), chat(GOOD_PART[1]))
    backend = _backend(fake)
    ann = backend.describe(request_)
    _assert_valid(ann)
    assert ann.rejected == 1
    assert ann.rejection_reasons[0].startswith(f"global: {category}: ")
    assert ann.backend == f"openai:{MODEL}+offline"
    for field in ("phrase", "sentence", "paragraph", "major_parts", "attributes",
                  "uncertain_attributes"):
        assert getattr(ann, field) == getattr(offline_ann, field), field
    # The part answers were fine and are kept.
    assert ann.part_descriptions[1] == (1, "handle: loop on the side of segment 0 to hold")
    stats = backend.stats
    assert stats["rejected"] == 1 and stats["by_reason"] == {category: 1}
    assert stats["accepted"] == 2 and stats["fallbacks"] == 1 and len(fake.requests) == 3


@pytest.mark.parametrize("answer,category", [
    (dict(GOOD_PART[1], segment_id="1"), "schema"),
    (dict(GOOD_PART[1], description=42), "schema"),
    ({"segment_id": 1, "name": "handle"}, "schema"),
    (dict(GOOD_PART[1], segment_id=True), "schema"),
    (dict(GOOD_PART[1], segment_id=99), "ungrounded"),
    (dict(GOOD_PART[1], segment_id=0), "ungrounded"),          # a valid id, not the one asked
    (dict(GOOD_PART[1], description="attached to segment 7"), "ungrounded"),
])
def test_bad_part_answer_falls_back_to_offline_description(fake, request_, answer, category):
    fake.script(chat(GOOD_GLOBAL), chat(GOOD_PART[0]), chat(answer))
    backend = _backend(fake)
    ann = backend.describe(request_)
    _assert_valid(ann)
    assert ann.rejected == 1 and ann.rejection_reasons[0].startswith(f"part 1: {category}: ")
    assert ann.part_descriptions == ((0, "body: open cylinder that holds the drink"),
                                     (1, HANDLE_OFFLINE))
    assert ann.phrase == "coffee mug"                          # the global answer stands
    assert ann.backend == f"openai:{MODEL}+offline"
    assert backend.stats["by_reason"] == {category: 1}


def test_ungrounded_segment_99_is_named_in_the_reason(fake, request_):
    fake.script(chat(GOOD_GLOBAL), chat(dict(GOOD_PART[0], segment_id=99)), chat(GOOD_PART[1]))
    ann = _backend(fake).describe(request_)
    _assert_valid(ann)
    assert ann.rejection_reasons == ("part 0: ungrounded: segment_id 99 is not one of [0, 1]",)
    assert ann.part_descriptions[0][1].startswith("body: 8 x 8 x 10 cm")


@pytest.mark.parametrize("changes", [
    {"major_parts": [{"name": "body", "segment_ids": [0]}, {"name": "lid", "segment_ids": [7]}]},
    {"major_parts": [{"name": "body", "segment_ids": [0, 99]}]},
    {"major_parts": [{"name": "body", "segment_ids": []}]},
    {"major_parts": []},
    {"paragraph": "The lid is segment 5."},
    {"sentence": "A mug; see segment_id 12."},
])
def test_ungrounded_global_answer_falls_back(fake, request_, offline_ann, changes):
    fake.script(chat(_global(**changes)), chat(GOOD_PART[0]), chat(GOOD_PART[1]))
    backend = _backend(fake)
    ann = backend.describe(request_)
    _assert_valid(ann)
    assert ann.rejected == 1 and ann.rejection_reasons[0].startswith("global: ungrounded: ")
    assert ann.phrase == offline_ann.phrase == "mug"
    assert ann.major_parts == ("body", "handle")
    assert backend.stats["by_reason"] == {"ungrounded": 1}


def test_http_500_everywhere_gives_the_offline_annotation(fake, request_, offline_ann):
    fake.script(raw(500, b"{}"), raw(500), raw(503))
    backend = _backend(fake)
    ann = backend.describe(request_)
    _assert_valid(ann)
    assert ann.rejection_reasons == ("global: http_error: HTTP 500", "part 0: http_error: HTTP 500",
                                     "part 1: http_error: HTTP 503")
    assert ann.rejected == 3
    assert dataclasses.replace(ann, backend="offline", rejected=0, rejection_reasons=()) == offline_ann
    assert ann.backend == f"openai:{MODEL}+offline"
    # The server stayed reachable, so every part was still asked.
    assert len(fake.requests) == 3
    assert backend.stats["by_reason"] == {"http_error": 3} and backend.stats["skipped"] == 0


def test_redirect_is_not_followed(fake, request_):
    fake.script(raw(302, b"", headers={"Location": "http://127.0.0.1:{port}/elsewhere"}),
                chat(GOOD_PART[0]), chat(GOOD_PART[1]))
    ann = _backend(fake).describe(request_)
    _assert_valid(ann)
    assert ann.rejection_reasons == ("global: http_error: HTTP 302",)
    assert [r["path"] for r in fake.requests] == ["/v1/chat/completions"] * 3


def test_timeout_is_rejected_and_stops_further_requests(fake, request_, offline_ann):
    fake.script(chat(GOOD_GLOBAL, delay=1.5), chat(GOOD_PART[0]), chat(GOOD_PART[1]))
    backend = _backend(fake, timeout=0.3)
    t0 = time.monotonic()
    ann = backend.describe(request_)
    elapsed = time.monotonic() - t0
    assert elapsed < 1.2
    _assert_valid(ann)
    assert ann.rejected == 1 and ann.rejection_reasons[0].startswith("global: timeout: ")
    assert ann.backend == f"openai:{MODEL}+offline"
    assert ann.phrase == offline_ann.phrase and ann.part_descriptions == offline_ann.part_descriptions
    assert len(fake.requests) == 1
    stats = backend.stats
    assert stats["by_reason"] == {"timeout": 1} and stats["skipped"] == 2 and stats["requests"] == 1


def test_timeout_on_a_part_keeps_the_global_answer(fake, request_):
    fake.script(chat(GOOD_GLOBAL), chat(GOOD_PART[0], delay=1.5), chat(GOOD_PART[1]))
    ann = _backend(fake, timeout=0.3).describe(request_)
    _assert_valid(ann)
    assert ann.phrase == "coffee mug"
    assert ann.rejection_reasons[0].startswith("part 0: timeout: ") and ann.rejected == 1
    assert ann.part_descriptions[1] == (1, HANDLE_OFFLINE)


def test_connection_refused_is_rejected(request_, offline_ann):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    backend = OpenAIChatBackend(f"http://127.0.0.1:{port}/v1", MODEL, timeout=2.0)
    ann = backend.describe(request_)
    _assert_valid(ann)
    assert ann.rejected == 1 and ann.rejection_reasons[0].startswith("global: connection: ")
    assert ann.phrase == offline_ann.phrase
    assert backend.stats["by_reason"] == {"connection": 1}


def test_stats_accumulate_across_calls(fake, request_):
    fake.script(chat(GOOD_GLOBAL), chat(GOOD_PART[0]), chat(dict(GOOD_PART[1], segment_id=99)),
                chat("nope"), raw(500), chat(GOOD_PART[1]))
    backend = _backend(fake)
    a, b = backend.describe(request_), backend.describe(request_)
    assert (a.rejected, b.rejected) == (1, 2)
    assert backend.stats == {"annotations": 2, "requests": 6, "accepted": 3, "rejected": 3,
                             "skipped": 0, "fallbacks": 2,
                             "by_reason": {"ungrounded": 1, "unparseable": 1, "http_error": 1}}
    assert backend.fallback.stats["annotations"] == 2


def test_max_images_subsamples_evenly(fake):
    rng = np.random.default_rng(1)
    views = _images(rng, 10, 16, 20)
    req = DescribeRequest("mug", parts=(BODY,), views=views, part_views=(views[:2],))
    fake.script(chat(dict(GOOD_GLOBAL, major_parts=[{"name": "body", "segment_ids": [0]}],
                          paragraph="A mug.")), chat(GOOD_PART[0]))
    ann = _backend(fake, max_images=3).describe(req)
    assert check_annotation(ann, (BODY,)) == [] and ann.rejected == 0
    got = images_of(fake.requests[0])
    assert len(got) == 3
    assert np.array_equal(got[0], views[0]) and np.array_equal(got[-1], views[-1])
    assert len(images_of(fake.requests[1])) == 2


def test_parts_without_highlighted_views_are_not_asked(fake, request_):
    req = dataclasses.replace(request_, part_views=())
    fake.script(chat(GOOD_GLOBAL))
    ann = _backend(fake).describe(req)
    _assert_valid(ann)
    assert len(fake.requests) == 1 and ann.rejected == 0
    assert ann.phrase == "coffee mug" and ann.part_descriptions[1] == (1, HANDLE_OFFLINE)
    assert ann.backend == f"openai:{MODEL}+offline"


# --------------------------------------------------------------------------- offline


def test_offline_annotation(offline_ann):
    ann = offline_ann
    _assert_valid(ann)
    assert ann.backend == "offline" and ann.rejected == 0
    assert ann.phrase == "mug"
    attrs = dict(ann.attributes)
    assert attrs["size"] == "small (8 x 9 x 10 cm)"
    for name in ("material", "color", "function"):
        assert attrs[name] == "unknown" and name in ann.uncertain_attributes
    # the phrase "mug" states the category, so it is not also marked unknown
    assert attrs["category"] == "mug" and "category" not in ann.uncertain_attributes
    assert ann.sentence.startswith("A mug, small (8 x 9 x 10 cm)")
    assert "size" not in ann.uncertain_attributes
    assert ann.major_parts == ("body", "handle")
    assert ann.part_descriptions == ((0, "body: 8 x 8 x 10 cm part, the largest part"),
                                     (1, HANDLE_OFFLINE))
    assert "0.5 kg" in ann.paragraph and "urdf" in ann.paragraph


def test_offline_takes_category_from_metadata_only():
    req = DescribeRequest("thing_7", metadata={"category": "mug", "material": "Unknown"})
    ann = OfflineBackend().describe(req)
    assert check_annotation(ann, ()) == []
    assert dict(ann.attributes) == {"category": "mug", "material": "unknown", "color": "unknown",
                                    "size": "unknown", "function": "unknown"}
    assert ann.phrase == "thing_7" and ann.major_parts == () and ann.part_descriptions == ()


@pytest.mark.parametrize("name,phrase", [
    ("mug.urdf", "mug"), ("mug", "mug"), ("/data/objects/Mug_03.obj", "mug"),
    ("CoffeeMug_v2.glb", "coffee mug"), ("003_cracker_box", "cracker box"),
    ("mug-c55e19a0", "mug"), ("blob000", "blob000"), ("blob000.urdf", "blob000"),
    ("package://assets/meshes/bottles.stl", "bottles"), ("", "object"),
])
def test_clean_asset_name(name, phrase):
    assert clean_asset_name(name) == phrase


def test_dimensions_and_size():
    assert parse_dimensions("0.08 x 0.09 x 0.1") == (0.08, 0.09, 0.1)
    assert parse_dimensions("[8, 9, 10] cm") == pytest.approx((0.08, 0.09, 0.1))
    assert parse_dimensions("0.1 0.2") is None and parse_dimensions("") is None
    assert size_class((0.082, 0.095, 0.1)) == "small (8.2 x 9.5 x 10 cm)"
    assert size_class((1.2, 0.6, 0.8)) == "large (1.2 x 0.6 x 0.8 m)"
    assert size_class((0.004, 0.005, 0.006)) == "tiny (4 x 5 x 6 mm)"


def test_part_geometry_positions():
    lid = Part(2, "lid", (0.0, 0.0, 0.12), (1, 0, 0), (0.08, 0.08, 0.005), 50)
    foot = Part(3, "piece_3", (0.0, 0.0, -0.02), (1, 0, 0), (0.02, 0.02, 0.02), 10)
    core = Part(4, "core", (0.0, 0.0, 0.051), (0, 0, 1), (0.01, 0.01, 0.09), 10)
    parts = (BODY, HANDLE, lid, foot, core)
    assert part_geometry_description(lid, parts) == "lid: 8 x 8 x 0.5 cm flat part above the body"
    assert part_geometry_description(foot, parts) == "piece 3: 2 x 2 x 2 cm part below the body"
    assert part_geometry_description(core, parts) == \
        "core: 1 x 1 x 9 cm elongated part at the centre of the body"
    assert part_geometry_description(BODY, (BODY,)) == "body: 8 x 8 x 10 cm part, the whole object"


# --------------------------------------------------------------------------- check_annotation


@pytest.mark.parametrize("changes,problem", [
    ({"part_descriptions": ((5, "x"),)}, "names part 5"),
    ({"part_descriptions": ((1, "x"), (1, "y"))}, "twice"),
    ({"part_descriptions": (("1", "x"),)}, "not int"),
    ({"attributes": (("category", "unknown"), ("material", "unknown"), ("color", "unknown"),
                     ("size", "small"), ("function", "unknown"), ("weight", "1 kg"))},
     "'weight' is not one of"),
    ({"attributes": (("category", "unknown"),)}, "given 0 times"),
    ({"attributes": (("category", "unknown"), ("material", "unknown"), ("color", "unknown"),
                     ("size", "small"), ("function", "unknown")),
      "uncertain_attributes": ("material", "color", "function")}, "'category' is 'unknown' but not"),
    ({"uncertain_attributes": ("category", "material", "color", "function", "size")},
     "'size' is uncertain"),
    ({"phrase": "x" * (MAX_TEXT + 1)}, "characters"),
    ({"phrase": ""}, "phrase is empty"),
    ({"sentence": 3}, "sentence is int"),
    ({"major_parts": ["body"]}, "major_parts is list"),
    ({"rejected": 2}, "rejection reasons"),
    ({"rejected": -1, "rejection_reasons": ()}, "rejected must be"),
])
def test_check_annotation_finds_problems(offline_ann, changes, problem):
    bad = dataclasses.replace(offline_ann, **changes)
    problems = check_annotation(bad, PARTS)
    assert any(problem in p for p in problems), problems


def test_check_annotation_rejects_non_annotation():
    assert check_annotation({"phrase": "mug"}, PARTS) != []


# --------------------------------------------------------------------------- config and request


def test_backend_from_config(monkeypatch):
    assert isinstance(backend_from_config({"backend": "offline"}), OfflineBackend)
    monkeypatch.setenv("AA_TEST_VLM_KEY", "k")
    b = backend_from_config({"backend": "openai", "endpoint": "https://vlm.example:8000/v1/",
                             "model": "Qwen/Qwen2.5-VL-7B-Instruct", "api_key_env": "AA_TEST_VLM_KEY",
                             "timeout": 5})
    assert isinstance(b, OpenAIChatBackend)
    assert b.url == "https://vlm.example:8000/v1/chat/completions" and b.timeout == 5.0
    assert b.name == "openai:Qwen/Qwen2.5-VL-7B-Instruct"


@pytest.mark.parametrize("cfg,message", [
    ({"backend": "gpt5"}, "unknown language backend"),
    ({"backend": "openai", "model": "m"}, "'endpoint'"),
    ({"backend": "openai", "endpoint": "http://h/v1"}, "'model'"),
    ({"backend": "openai", "endpoint": "ftp://h/v1", "model": "m"}, "http(s)"),
    ({"backend": "openai", "endpoint": "localhost:8000", "model": "m"}, "http(s)"),
    ({"backend": "openai", "endpoint": "http://h/v1", "model": "m", "timeout": -1}, "positive"),
    ({"backend": "openai", "endpoint": "http://h/v1", "model": "m", "timeout": "soon"}, "number"),
    ({"backend": "openai", "endpoint": "http://h/v1", "model": "m",
      "api_key_env": "AA_TEST_SURELY_UNSET_VAR"}, "is not set"),
    ({"backend": "offline", "endpiont": "http://h/v1"}, "unknown language config keys"),
])
def test_backend_from_config_errors(cfg, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        backend_from_config(cfg)


def test_describe_request_validation():
    img = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(ConfigError, match="one per part"):
        DescribeRequest("mug", parts=PARTS, views=(img,), part_views=((img,),))
    with pytest.raises(ConfigError, match="uint8"):
        DescribeRequest("mug", views=(np.zeros((4, 4, 3), np.float32),))
    with pytest.raises(ConfigError, match="uint8"):
        DescribeRequest("mug", views=(np.zeros((4, 4), np.uint8),))
    with pytest.raises(ConfigError, match="duplicate"):
        DescribeRequest("mug", parts=(BODY, BODY))
    req = DescribeRequest("mug", metadata={"mass": 0.5}, views=[img])
    assert req.metadata == (("mass", "0.5"),) and isinstance(req.views, tuple)


def test_language_annotation_is_the_schema_type(offline_ann):
    assert isinstance(offline_ann, LanguageAnnotation)
    hash(offline_ann)                              # tuples throughout: usable as a key
    assert {offline_ann: 1}[offline_ann] == 1


def test_a_support_the_vlm_names_is_the_one_hanging_uses(fake, tmp_path):
    """Grounding a mug tree with a VLM that calls one branch a hook: the tree's anchors for hanging are that branch,
    and hanging pairs the ring with that branch's support only; with the offline annotation, with both."""
    from aa_core.assets import pairwise_kinds as pk
    from aa_core.assets.loading import load_asset
    from aa_core.grounding.ground import anchor_labels, ground
    from aa_core.skills.hanging.generation import frame_pairs

    tree, ring = (load_asset(str(make(tmp_path, seed=0).urdf)) for make in (pk.mug_tree, pk.ring))
    offline = ground(tree)
    branches = [p for p in offline.parts if p.label.startswith("appendage")]
    assert len(branches) == 2
    named = max(branches, key=lambda p: p.center[2])
    ids = [p.part_id for p in offline.parts]
    answer = dict(GOOD_GLOBAL, phrase="mug tree", sentence="A stand with arms to hang mugs on.",
                  paragraph=f"A post on a disc. Segment {named.part_id} is a hook.",
                  major_parts=[{"name": "stand", "segment_ids": ids}])
    parts = [chat({"segment_id": i, "name": "hook" if i == named.part_id else "arm", "description": "unknown"})
             for i in ids]
    fake.script(chat(answer), *parts)
    grounded = ground(tree, backend=_backend(fake))
    assert grounded.language.backend == f"openai:{MODEL}"
    assert [p.label for p in grounded.parts] == [p.label for p in offline.parts]
    assert [(r.affordance, r.part_id) for r in grounded.regions if r.affordance == "hang-on"] == [
        ("hang-on", named.part_id)]

    def supports(g):
        labels = anchor_labels(g.anchors, g.parts, g.cloud.points, g.labels, "hanging")
        return [b for _, b in frame_pairs(ring, tree, None, labels)]

    assert len(supports(offline)) == 2
    kept = supports(grounded)
    assert len(kept) == 1
    assert np.linalg.norm(np.asarray(kept[0].point) - np.asarray(named.center)) < 0.03


# --------------------------------------------------------------------------- scene language

SCENE_ANSWER = {
    "room_type": "storage room",
    "zones": [{"name": "work", "objects": ["table"]}, {"name": "storage", "objects": ["cabinet", "shelf"]}],
    "relations": [{"subject": "cabinet", "relation": "near", "object": "table"}],
    "navigation": "Two rooms joined by a doorway in the shared wall.",
    "interaction_regions": [{"object": "shelf", "region": "the floor west of it"}],
}


@pytest.fixture(scope="module")
def rooms():
    from aa_testing import two_rooms_asset

    return {d: two_rooms_asset(d) for d in (True, False)}


@pytest.fixture(scope="module")
def scene_req(rooms):
    from aa_core.grounding.scene_language import scene_request
    from aa_core.skills.navigation.maps import scene_maps, scene_objects

    a = rooms[True]
    return scene_request(a, scene_objects(a), scene_maps(a), views=True)


def test_offline_scene_language_says_what_the_names_and_the_free_floor_say(rooms):
    from aa_core.grounding.scene_language import scene_language

    open_, sealed = scene_language(rooms[True]), scene_language(rooms[False])
    assert open_.backend == "offline" and open_.room_type == "unknown"   # no name says which room
    assert dict(open_.zones) == {"storage": ("cabinet", "shelf"), "preparation": ("table",)}
    assert "one connected region" in open_.navigation
    assert "2 separate regions" in sealed.navigation
    regions = dict(open_.interaction_regions)
    assert set(regions) == {"table", "cabinet", "shelf"} and all("free floor" in r for r in regions.values())


def test_a_vlm_gets_eight_room_views_and_the_top_view_and_its_grounded_answer_is_kept(fake, scene_req):
    from aa_core.grounding.scene_language import describe_scene

    assert len(scene_req.views) == 8 and scene_req.top_view is not None
    fake.script(chat(SCENE_ANSWER))
    backend = _backend(fake, max_images=9)
    s = describe_scene(scene_req, backend)
    assert s.backend == f"openai:{MODEL}" and s.rejected == 0
    assert s.room_type == "storage room" and dict(s.zones)["storage"] == ("cabinet", "shelf")
    assert s.relations == (("cabinet", "near", "table"),)
    (req,) = fake.requests
    images = images_of(req)
    assert len(images) == 9 and images[-1].shape == scene_req.top_view.shape
    assert all(im.shape == scene_req.views[0].shape for im in images[:8])
    assert "- shelf (" in text_of(req) and "one connected region" in text_of(req)


@pytest.mark.parametrize("change, category", [
    ({"zones": [{"name": "storage", "objects": ["sofa"]}]}, "ungrounded"),
    ({"relations": [{"subject": "table", "relation": "hovers over", "object": "shelf"}]}, "schema"),
    ({"navigation": None}, "schema"),
])
def test_an_answer_naming_what_is_not_there_or_malformed_falls_back_to_offline(fake, scene_req, change, category):
    from aa_core.grounding.scene_language import describe_scene, offline_scene_language

    fake.script(chat({**SCENE_ANSWER, **change}))
    backend = _backend(fake)
    s = describe_scene(scene_req, backend)
    offline = offline_scene_language(scene_req)
    assert s.backend == f"openai:{MODEL}+offline" and s.rejected == 1 and category in s.rejection_reasons[0]
    assert (s.room_type, s.zones, s.navigation) == (offline.room_type, offline.zones, offline.navigation)
    assert backend.stats["by_reason"][category] == 1
    # max_images 8: seven room views and the top view
    assert len(images_of(fake.requests[0])) == 8


def test_an_object_is_no_scene_and_has_no_scene_language():
    from aa_core.assets.loading import load_asset
    from aa_core.grounding.scene_language import scene_language
    from aa_testing import MUG_URDF

    assert scene_language(load_asset(str(MUG_URDF))).room_type == ""

"""The malformed-input phases of ``col bench attack`` (``attack.py``): schemathesis over the
OpenAPI schema and the websocket fuzzer on ``attack_cases.py``'s frames."""

from __future__ import annotations

import json
import time
from collections import Counter

from app.bench.attack_cases import ws_cases
from app.bench.serverproc import Server

WS_FUZZ_RATE = 100.0
"""Frames a second of the websocket fuzzer (the flood limit is 200)."""


# ----------------------------------------------------------------------------- 1. schemathesis


def attack_openapi(srv: Server, token: str, examples: int) -> dict:
    """Schemathesis over the schema, with and without the token: cases, statuses, failed checks."""
    import schemathesis
    from schemathesis import GenerationMode

    schema = schemathesis.openapi.from_url(srv.url + "/openapi.json")
    codes, failures, errors = Counter(), Counter(), []
    passes = [({"Authorization": f"Bearer {token}"}, examples), ({}, max(1, examples // 3))]
    for headers, n in passes:
        for result in schema.get_all_operations():
            op = result.ok()
            for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
                try:
                    _fuzz(srv, op, mode, n, headers, codes, failures)
                except Exception as exc:  # the strategy could not generate (e.g. no invalid case exists)
                    errors.append(f"{op.label} {mode.value}: {type(exc).__name__}")
    return {"cases": sum(codes.values()), "status": dict(sorted(codes.items())),
            "5xx": sum(v for k, v in codes.items() if k >= 500), "check_failures": dict(failures.most_common(20)),
            "not_generated": errors}  # fmt: skip


def _fuzz(srv: Server, op, mode, n: int, headers: dict, codes: Counter, failures: Counter) -> None:
    """``n`` cases of one operation: each sent, its status counted, the response checked."""
    from hypothesis import HealthCheck, Phase, given, settings
    from schemathesis.checks import not_a_server_error
    from schemathesis.specs.openapi.checks import (
        content_type_conformance,
        response_schema_conformance,
        status_code_conformance,  # fmt: skip
    )

    checks = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]

    @settings(max_examples=n, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck), derandomize=True)  # fmt: skip
    @given(case=op.as_strategy(generation_mode=mode))
    def one(case):
        r = case.call(base_url=srv.url, headers=headers, timeout=30)
        codes[r.status_code] += 1
        try:
            case.validate_response(r, checks=checks)
        except Exception as exc:  # a FailureGroup of the checks that failed
            for f in getattr(exc, "exceptions", [exc]):
                failures[f"{op.label}: {getattr(f, 'title', type(f).__name__)}"] += 1

    one()


# ----------------------------------------------------------------------------- 2. websocket fuzzer


def attack_websocket(ws_url: str, seed: int) -> dict:
    """Each malformed frame on an open connection: its answer (error, or close 1009 if oversize)."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    outcomes, failures, ws = Counter(), [], None
    for name, frame, expect in ws_cases(seed):
        time.sleep(1.0 / WS_FUZZ_RATE)  # under the flood limits: each frame is judged on its own
        if ws is None:
            ws = connect(ws_url, open_timeout=30, max_size=1 << 20)
        try:
            ws.send(frame)
            got = _answer(ws)
        except ConnectionClosed as exc:
            got, ws = f"close {exc.rcvd.code if exc.rcvd else 'abnormal'}", None
        outcomes[got] += 1
        if got != expect:
            failures.append(f"{name}: {got} (expected {expect})")
        if ws is not None and got.startswith("close"):
            ws = None
    if ws is not None:
        ws.close()
    return {"cases": sum(outcomes.values()), "outcomes": dict(outcomes), "failures": len(failures),
            "failed": failures[:10]}  # fmt: skip


def _answer(ws, timeout: float = 5.0) -> str:
    """``"error"`` at the first error reply (state messages skipped); ConnectionClosed passes."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            msg = json.loads(ws.recv(timeout=left))
        except TimeoutError:
            break
        if msg.get("type") == "error":
            return "error"
    return "no answer"

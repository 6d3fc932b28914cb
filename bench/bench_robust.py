"""A service that cannot wedge (issue #20): bad inputs, stranded runs, orphans, open routes.

    .venv/bin/python bench/bench_robust.py --json        # every part (~4-6 min on 2 shared cores)
    .venv/bin/python bench/bench_robust.py --json --only orphans --kills 2

Against real `fri serve` processes with the tiny trial (tests/service_helpers.py), a real SQLite
store and real worker processes:

1. bad inputs: hand-made malformed requests (path traversal, NaN/Infinity, deep nesting, huge and
   lying bodies, bad UTF-8, form content types, foreign Host and Origin, oversized headers) —
   how many were tried, how many got a 5xx or no answer;
2. runs stranded: 100 concurrent POST /api/runs with ``--max-queue 1``, then runs on a store
   whose budget (``--max-store-mb``) a run's analysis overflows — how many rows never end;
3. orphans: processes of the server's session alive 5 s after ``kill -9`` of the server alone,
   mid-run, over several kills, and how long until none is left (up to 90 s);
4. open routes: every operation of /openapi.json plus /docs, the dashboard and the WebSocket,
   without the token, on a server started with ``--token-file``.

Figures go to docs/benchmarks.md by hand, with the command and the date.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import re
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.servers import FriServer  # noqa: E402
from tests.service_helpers import tiny_protocol  # noqa: E402

QUICK = tiny_protocol()
ENDED = ("done", "failed", "cancelled", "interrupted")


def bad_requests(url: str) -> dict:
    """Malformed requests, each sent once; 5xx and requests left unanswered are counted."""
    huge = "x" * 2_000_000
    deep = "[" * 5000 + "]" * 5000
    cases = [("GET", f"/api/runs/{p}", None, {}) for p in
             ("..%2F..%2Fetc%2Fpasswd", "%00", "0" * 13, "ZZZZZZZZZZZZ", "0123456789ab/trials/-1",
              "0123456789ab/trials/99999999999", "0123456789ab/maps/..%2Fx.nii.gz",
              "0123456789ab/slices.png?cut=nan", "0123456789ab/slices.png?threshold=inf")]
    cases += [("GET", f"/api/{p}", None, {}) for p in
              ("connectomes/..%2F..%2Fetc", "lesions/%2e%2e", "objects/check?spec=" + "box:" + "9" * 400,
               "protocols/" + "a" * 300, "runs?limit=-1", "runs?offset=1e99", "timeline", "atlas/planes?x=nan")]
    bodies = ['{"protocol": NaN}', '{"protocol": "quick", "seed": Infinity}', deep, '{"protocol": "' + huge + '"}',
              '{"protocol": {"name": "x", "conditions": [' + '{"name": "a"},' * 3000 + '{}]}}',
              b'{"protocol": "\xff\xfe"}', '{"protocol": "quick", "trials_per_condition": 1e308}', "[]", "null",
              '{"protocol": "quick", "extra": 1}']
    for path in ("/api/runs", "/api/protocols", "/api/protocols/validate", "/api/scene/show"):
        cases += [("POST", path, b, {"Content-Type": "application/json"}) for b in bodies]
    cases += [("POST", "/api/runs", '{"protocol": "quick"}', {"Content-Type": t})
              for t in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x")]
    cases += [("POST", "/api/runs", '{"protocol": "quick"}', {"Content-Type": "application/json", **h})
              for h in ({"Origin": "http://evil.example"}, {"Sec-Fetch-Site": "cross-site"},
                        {"Host": "rebound.evil.example"}, {"Idempotency-Key": "\u00e9".encode("latin-1") * 10},
                        {"Idempotency-Key": "k" * 500})]
    cases += [("GET", "/api/health", None, {"X-Big": "y" * 200_000})]
    cases += [(m, "/api/runs/0123456789ab", None, {}) for m in ("PUT", "PATCH", "OPTIONS", "TRACE")]
    fivexx, no_answer = [], []
    with httpx.Client(base_url=url, timeout=30) as client:
        for method, path, body, headers in cases:
            try:
                r = client.request(method, path, content=body, headers=headers)
            except httpx.HTTPError as exc:
                if "X-Big" not in headers:  # a refused head may close the connection: that is an answer
                    no_answer.append((method, path[:60], type(exc).__name__))
                continue
            if r.status_code >= 500:
                fivexx.append((method, path[:60], r.status_code))
    lying = _lying_content_length(url)
    return {"tried": len(cases) + 1, "fivexx": len(fivexx), "fivexx_cases": fivexx[:5],
            "unanswered": len(no_answer), "unanswered_cases": no_answer[:5], "lying_content_length": lying}


def _lying_content_length(url: str) -> str:
    """A Content-Length longer than the body sent: the server must give up on it, not hang."""
    host, port = url.rsplit("/", 1)[-1].split(":")
    with socket.create_connection((host, int(port)), timeout=60) as s:
        s.sendall(b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                  b"Content-Length: 1000\r\n\r\n{\"protocol\"")
        t0 = time.monotonic()
        try:
            data = s.recv(1000)
        except socket.timeout:
            return "no answer in 60 s"
    return f"closed after {time.monotonic() - t0:.1f} s ({data[:12]!r})"


def _wait_all(url: str, timeout_s: float = 300.0) -> tuple[int, int]:
    """(rows, rows that never reached a final status within ``timeout_s``)."""
    runs = httpx.get(url + "/api/runs", params={"limit": 1000}, timeout=30).json()
    deadline = time.monotonic() + timeout_s
    stranded = 0
    for r in runs:
        while True:
            st = httpx.get(f"{url}/api/runs/{r['id']}", timeout=30).json()["status"]
            if st in ENDED:
                break
            if time.monotonic() > deadline:
                stranded += 1
                break
            time.sleep(0.2)
    return len(runs), stranded


def stranded_runs(tmp: Path) -> dict:
    with FriServer(tmp / "race", tiny=True, sleep_s=0.3, workers=1, args=("--max-queue", "1")) as server:
        with cf.ThreadPoolExecutor(32) as pool:
            codes = list(pool.map(lambda _: httpx.post(server.url + "/api/runs", json={"protocol": QUICK},
                                                       timeout=60).status_code, range(100)))
        rows, stranded = _wait_all(server.url)
        race = {"posts": 100, "accepted": codes.count(202), "refused_429": codes.count(429), "rows": rows,
                "stranded": stranded}
    with FriServer(tmp / "full", tiny=True, workers=1, args=("--max-store-mb", "12")) as server:
        codes = [httpx.post(server.url + "/api/runs", json={"protocol": QUICK}, timeout=60).status_code
                 for _ in range(6)]
        rows, stranded = _wait_all(server.url)
        health = httpx.get(server.url + "/api/health", timeout=30).json()
        full = {"posts": 6, "codes": codes, "rows": rows, "stranded": stranded, "health": health["status"]}
    return {"race": race, "store_full": full}


def _session(sid: int) -> list[int]:
    out = []
    for entry in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            out.append(int(entry))
    return out


def orphans(tmp: Path, kills: int = 4) -> dict:
    left, children, gone_s = [], [], []
    for _ in range(kills):
        server = FriServer(tmp / "orphans", tiny=True, sleep_s=2, workers=2).start()
        httpx.post(server.url + "/api/runs", json={"protocol": QUICK}, timeout=60)
        time.sleep(3.0)  # trials in the workers
        children.append(len(_session(server.proc.pid)) - 1)
        os.kill(server.proc.pid, signal.SIGKILL)
        server.proc.wait()
        t0 = time.monotonic()
        time.sleep(5.0)
        left.append(len(_session(server.proc.pid)))
        while _session(server.proc.pid) and time.monotonic() - t0 < 90:  # how long the rest lives on
            time.sleep(0.5)
        gone_s.append(round(time.monotonic() - t0, 1) if not _session(server.proc.pid) else None)
        server.kill()  # whatever is left, before the next start
    return {"kills": kills, "children_before": children, "orphans_after": left, "orphans_total": sum(left),
            "all_gone_after_s": gone_s}


def open_routes(tmp: Path) -> dict:
    token_file = tmp / "token"
    token_file.write_text("bench-secret\n")
    with FriServer(tmp / "token-data", tiny=True, token="bench-secret",
                   args=("--token-file", str(token_file))) as server:
        doc = httpx.get(server.url + "/openapi.json", headers=server.headers, timeout=30).json()
        requests = []
        for path, ops in doc["paths"].items():
            filled = re.sub(r"\{(\w+)\}", lambda m: "0123456789ab" if m.group(1) == "run_id" else "0", path)
            requests += [(m.upper(), filled) for m in ops]
        requests += [("GET", p) for p in ("/docs", "/redoc", "/openapi.json", "/", "/js/app.js")]
        open_ = [(m, p, r.status_code) for m, p in requests
                 if (r := httpx.request(m, server.url + p, json={} if m != "GET" else None, timeout=30)
                     ).status_code != 401]
        ws = _ws_without_token(server.url)
    return {"requests": len(requests) + 1, "open": len(open_) + (ws != "refused"), "open_cases": open_[:5],
            "websocket": ws}


def _ws_without_token(url: str) -> str:
    import websockets.sync.client as wsc

    try:
        with wsc.connect(url.replace("http", "ws") + "/api/runs/0123456789ab/live", open_timeout=30) as ws:
            ws.recv(timeout=5)
    except Exception as exc:  # noqa: BLE001 — refused is the expected answer
        return "refused" if "403" in str(exc) or "rejected" in str(exc) else f"error: {exc}"
    return "open"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--kills", type=int, default=4)
    parser.add_argument("--only", choices=("bad_inputs", "open_routes", "orphans", "stranded"), default=None,
                        help="measure one part only")
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="fri-bench-robust-"))
    out = {}
    if args.only in (None, "bad_inputs"):
        with FriServer(tmp / "bad", tiny=True, workers=1) as server:
            out["bad_inputs"] = bad_requests(server.url)
    if args.only in (None, "open_routes"):
        out["open_routes"] = open_routes(tmp)
    if args.only in (None, "orphans"):
        out["orphans"] = orphans(tmp, args.kills)
    if args.only in (None, "stranded"):
        out.update(stranded_runs(tmp))
    print(json.dumps(out, indent=2) if args.json else out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

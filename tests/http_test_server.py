#!/usr/bin/env python3
"""A web server for the HTTP Zarr tests and benchmarks (tests/test_http_cli.cpp, docs/benchmarks.md).

Serves ROOT on 127.0.0.1 (port 0: a free one; the first line on stdout is "port N"), HTTP/1.1 with
keep-alive and Range requests (206), and can be made slow, flaky or hostile:
  --latency-ms MS   sleeps MS before each answer
  --fail F          answers a fraction F of chunk requests 503
  --drop F          closes the connection without an answer on a fraction F of chunk requests
                    (neither fails one path more than --max-failures times, so a client that tries
                    again enough always gets every chunk)
  --hostile KIND    answers every chunk request (metadata files are served as they are) with
                    wrong-size (the chunk and 37 extra bytes), never-ends (a Content-Length the body
                    never reaches, a byte every 0.2 s), endless (no length, zeros until the client
                    stops), redirect-loop (302 to itself), gzip-bomb (Content-Encoding gzip of 32 MiB
                    of zeros), forbidden (403), unauthorized (401)
  --log FILE        appends "503 PATH" / "drop PATH" for each failure made
  --access-log FILE appends "SECONDS PATH" (since the server started, when the request came) for
                    every request: which objects a client fetches, in which order, how many at once
"""
import argparse
import gzip
import http.server
import os
import random
import sys
import threading
import time
import urllib.parse

METADATA = {".zarray", ".zattrs", ".zgroup", "zarr.json"}

p = argparse.ArgumentParser()
p.add_argument("root")
p.add_argument("--port", type=int, default=0)
p.add_argument("--latency-ms", type=float, default=0)
p.add_argument("--fail", type=float, default=0)
p.add_argument("--drop", type=float, default=0)
p.add_argument("--max-failures", type=int, default=2)
p.add_argument("--seed", type=int, default=1)
p.add_argument("--hostile", default="")
p.add_argument("--log", default="")
p.add_argument("--access-log", default="")
args = p.parse_args()

lock = threading.Lock()
rng = random.Random(args.seed)
failures = {}
started = time.monotonic()
bomb = gzip.compress(b"\0" * (32 << 20), 6) if args.hostile == "gzip-bomb" else b""


def note(kind, path):
    if args.log:
        with lock, open(args.log, "a") as f:
            f.write(f"{kind} {path}\n")


class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    # The headers and the body go out as two writes: without TCP_NODELAY, Nagle's algorithm holds
    # a small body until the client's delayed ACK (40 ms more per request than --latency-ms).
    disable_nagle_algorithm = True

    def log_message(self, *a):
        pass

    def answer(self, status, body=b"", headers=()):
        self.send_response(status)
        for k, v in headers:
            self.send_header(k, v)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):
        if args.access_log:
            with lock, open(args.access_log, "a") as f:
                f.write(f"{time.monotonic() - started:.3f} {self.path}\n")
        if args.latency_ms:
            time.sleep(args.latency_ms / 1000)
        rel = urllib.parse.unquote(urllib.parse.urlparse(self.path).path).lstrip("/")
        path = os.path.realpath(os.path.join(args.root, rel))
        if not path.startswith(os.path.realpath(args.root)):
            return self.answer(403)
        chunk = os.path.basename(path) not in METADATA
        if chunk and (args.fail or args.drop):
            with lock:
                r = rng.random()
                allowed = failures.get(rel, 0) < args.max_failures
                if allowed and r < args.fail + args.drop:
                    failures[rel] = failures.get(rel, 0) + 1
            if allowed and r < args.drop:
                note("drop", rel)
                self.close_connection = True
                return
            if allowed and r < args.fail + args.drop:
                note("503", rel)
                return self.answer(503, b"busy")
        if chunk and args.hostile == "redirect-loop":
            return self.answer(302, b"", [("Location", self.path)])
        if chunk and args.hostile in ("forbidden", "unauthorized"):
            return self.answer(403 if args.hostile == "forbidden" else 401, b"no")
        if not os.path.isfile(path):
            return self.answer(404, b"not found")
        data = open(path, "rb").read()
        if chunk and args.hostile == "wrong-size":
            data += b"\x01" * 37
        if chunk and args.hostile == "gzip-bomb":
            return self.answer(200, bomb, [("Content-Encoding", "gzip")])
        if chunk and args.hostile in ("never-ends", "endless"):
            self.send_response(200)
            if args.hostile == "never-ends":
                self.send_header("Content-Length", str(len(data) + 1000))
            else:
                self.close_connection = True
            self.end_headers()
            try:
                self.wfile.write(data)
                while True:
                    if args.hostile == "never-ends":
                        time.sleep(0.2)
                        self.wfile.write(b"\0")
                    else:
                        self.wfile.write(b"\0" * 65536)
                    self.wfile.flush()
            except OSError:
                return
        rng_header = self.headers.get("Range")
        if rng_header and rng_header.startswith("bytes="):
            a, _, b = rng_header[6:].partition("-")
            n = len(data)
            if a == "":
                first, last = max(0, n - int(b)), n - 1
            else:
                first, last = int(a), min(n - 1, int(b) if b else n - 1)
            if first >= n or first > last:
                return self.answer(416, b"", [("Content-Range", f"bytes */{n}")])
            return self.answer(206, data[first:last + 1], [("Content-Range", f"bytes {first}-{last}/{n}")])
        return self.answer(200, data)


class Server(http.server.ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = 128


server = Server(("127.0.0.1", args.port), Handler)
print(f"port {server.server_address[1]}", flush=True)
server.serve_forever()

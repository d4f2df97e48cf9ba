#!/usr/bin/env python3
"""The server is on the supported gRPC and protobuf API only (issue 16): fails when a file of server/ uses gRPC's
internals (grpc::internal, grpc_core, the raw or streamed method markers that need an internal handler), looks
symbols up at run time (dlsym, a mangled name), or writes protobuf's wire format by hand (a tag as a literal, a
hand-written varint). The supported ways are in server/read_after_authorizing.h (the token before the message)
and grpc::SerializationTraits (the messages, serialized by protobuf).

Usage: supported_api_test.py SOURCE_DIR
"""
import pathlib
import re
import sys

FORBIDDEN = [
    (r"grpc::internal\b|\binternal::(Callback|ServerReactor|RpcMethod)", "gRPC's internal namespace"),
    (r"\bgrpc_core\b", "gRPC core's internals"),
    (r"\bMarkMethod(Raw|Streamed|RawCallback|Callback)\b", "a method handler of gRPC's internals"),
    (r"\bdlsym\b|\bdlopen\b|_ZN\w+", "a symbol looked up at run time"),
    (r"\bPutVarint\b|\bVarintSize\b|\bWireFormatLite\b", "protobuf's wire format written by hand"),
    (r"\bgrpc_slice_malloc\b|GRPC_SLICE_START_PTR", "a message assembled in a raw slice"),
]


def main():
    root = pathlib.Path(sys.argv[1])
    files = sorted(p for p in (root / "server").rglob("*") if p.suffix in (".h", ".cc"))
    if not files:
        print(f"no server sources under {root}")
        return 1
    failures = 0
    for path in files:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("//", 1)[0]  # comments may name what is not used
            for pattern, what in FORBIDDEN:
                if re.search(pattern, code):
                    print(f"{path.relative_to(root)}:{number}: {what}: {line.strip()}")
                    failures += 1
    print(f"{len(files)} server files checked, {failures} uses of unsupported API")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

"""Compile the ``.proto`` files of this folder into the committed ``*_pb2.py`` / ``*_pb2.pyi`` modules.

``valet messages generate`` rewrites them; ``valet messages check`` exits 1 if any is stale.
Uses grpcio-tools' bundled protoc, pinned in constraints.txt so the output is reproducible.
Foxglove's schemas (``import "foxglove/RawImage.proto"``) come from the installed
``foxglove-schemas-protobuf`` package, which ships compiled modules but no ``.proto`` files: protoc
reads them from a descriptor set made of those modules, and the generated import of
``foxglove.X_pb2`` is pointed at ``foxglove_schemas_protobuf.X_pb2``.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def protos() -> list[Path]:
    return sorted(HERE.glob("*.proto"))


_FOXGLOVE_IMPORT = re.compile(r"^from foxglove import (\w+_pb2)", re.M)


def _foxglove_descriptors(path: Path) -> None:
    """Write a FileDescriptorSet of every Foxglove schema our .proto files import."""
    from common.messages import descriptor_set

    wanted = {m for p in protos() for m in re.findall(r'^import "foxglove/(\w+)\.proto";', p.read_text(), re.M)}
    path.write_bytes(descriptor_set([f"foxglove.{name}" for name in sorted(wanted)]))


_SIBLING_IMPORT = re.compile(r"^import (\w+_pb2)", re.M)


def generate(out_dir: Path) -> list[Path]:
    from grpc_tools import protoc  # test/dev dependency only

    files = [p.name for p in protos()]
    with tempfile.TemporaryDirectory() as tmp:
        desc = Path(tmp) / "foxglove.desc"
        _foxglove_descriptors(desc)
        rc = protoc.main(["protoc", f"-I{HERE}", f"--descriptor_set_in={desc}", f"--python_out={out_dir}",
                          f"--pyi_out={out_dir}", *files])
    if rc != 0:
        raise RuntimeError(f"protoc failed with {rc}")
    out = sorted(p for p in out_dir.iterdir() if p.name.endswith(("_pb2.py", "_pb2.pyi")))
    for p in out:
        text = _FOXGLOVE_IMPORT.sub(r"from foxglove_schemas_protobuf import \1", p.read_text())
        # protoc writes an import of a sibling .proto as a top-level module; ours live in this package
        p.write_text(_SIBLING_IMPORT.sub(r"from common.messages import \1", text))
    return out


def stale() -> list[str]:
    """Names of generated modules that differ from what protoc makes now."""
    with tempfile.TemporaryDirectory() as tmp:
        out = []
        for p in generate(Path(tmp)):
            committed = HERE / p.name
            if not committed.exists() or committed.read_bytes() != p.read_bytes():
                out.append(p.name)
        return out


def main(argv: list[str]) -> int:
    cmd = argv[0] if argv else "check"
    if cmd == "generate":
        for p in generate(HERE):
            print(f"wrote {p.relative_to(HERE.parent.parent)}")
        return 0
    if cmd == "check":
        bad = stale()
        if bad:
            print(f"stale generated modules: {', '.join(bad)} (run: valet messages generate)", file=sys.stderr)
            return 1
        print("generated modules are up to date")
        return 0
    print("usage: valet messages generate|check", file=sys.stderr)
    return 2

"""The compiled parsers over many inputs, for LeakSanitizer (`.ci/sanitized` runs it with leak detection on and
Python's own allocations suppressed): every OBJ statement walk on one thread and on several (small chunks, so
that small files are cut), the library walk, and the ASCII PLY rows, over generated files, the samples, the
fuzz crashes and their truncations. Prints what it parsed; a leak is the sanitizer's report at exit.

    python tests/fuzz/parse_for_leaks.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def inputs() -> list[bytes]:
    generated = ("".join(f"v {i} {i % 7} {i % 11}\nvt 0.{i % 9} 0.5\n" for i in range(3000)) +
                 "mtllib a.mtl\nusemtl m\n" +
                 "".join(f"f {i + 1}/{i + 1} {i + 2}/{i + 2} {i + 3}/{i + 3}\n" for i in range(2990))).encode()
    broken = generated.replace(b"f 100/100", b"f 100/x", 1)  # an error in a later chunk
    files = [generated, broken, b"\xef\xbb\xbfv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", b"f 1/-5 2 3\n"]
    files += [p.read_bytes() for p in sorted((ROOT / "samples").glob("*.obj"))]
    files += [p.read_bytes() for p in sorted((ROOT / "tests" / "fuzz" / "crashes").iterdir()) if p.is_file()]
    return files + [data[:len(data) // 2] for data in files]


def main() -> int:
    sys.path.insert(0, str(ROOT))
    from voxelize_cli import _parsers

    count = 0
    for data in inputs():
        for threads, chunk in ((1, 1 << 22), (2, 1 << 10), (4, 1 << 8)):
            _parsers.parse_obj(data, 16, threads, chunk)
            count += 1
        _parsers.obj_libraries(data, 16)
        start = data.find(b"end_header\n")
        if start >= 0:
            for width in (3, 6):
                _parsers.ascii_rows(data, start + 11, 4, width)
        count += 1
    print(f"{count} parses")
    return 0


if __name__ == "__main__":
    sys.exit(main())

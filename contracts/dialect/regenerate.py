"""``python -m contracts.dialect.regenerate``: rebuild ``generated/firefight.py`` from ``firefight.xml``.

The dialect includes ``ardupilotmega.xml``; that file and everything it includes are copied
from the installed pymavlink (pinned in pyproject.toml) into a temporary directory next to
our XML, and pymavlink's own ``mavgen`` writes the Python (MAVLink 2) module. The output is
byte-for-byte a function of ``firefight.xml`` and the pymavlink version; a test regenerates
it and compares it with the committed file (``--check`` does the same from the shell).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shutil
import sys
import tempfile
from pathlib import Path

__all__ = ["XML_PATH", "GENERATED_PATH", "generate", "main"]

XML_PATH = Path(__file__).with_name("firefight.xml")
GENERATED_PATH = Path(__file__).with_name("generated") / "firefight.py"


def _copy_includes(src_dir: Path, name: str, dst_dir: Path, done: set[str]) -> None:
    """Copy ``name`` and (recursively) every XML it includes from pymavlink's dialect dir."""
    if name in done:
        return
    done.add(name)
    path = src_dir / name
    shutil.copyfile(path, dst_dir / name)
    for inc in re.findall(r"<include>\s*([^<\s]+)\s*</include>", path.read_text(encoding="utf-8")):
        _copy_includes(src_dir, inc, dst_dir, done)


def generate() -> bytes:
    """The generated module's bytes (nothing is written)."""
    from pymavlink.dialects import v20
    from pymavlink.generator import mavgen

    src_dir = Path(v20.__file__).parent
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        shutil.copyfile(XML_PATH, tmp_dir / XML_PATH.name)
        for inc in re.findall(r"<include>\s*([^<\s]+)\s*</include>", XML_PATH.read_text(encoding="utf-8")):
            _copy_includes(src_dir, inc, tmp_dir, set())
        out = tmp_dir / "gen" / "firefight.py"  # the file name becomes the module's DIALECT
        out.parent.mkdir()
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="Python3", validate=False)
        with contextlib.redirect_stdout(io.StringIO()):  # mavgen narrates every file it parses
            ok = mavgen.mavgen(opts, [str(tmp_dir / XML_PATH.name)])
        if ok is False:
            raise RuntimeError("mavgen failed on firefight.xml")
        return out.read_bytes()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m contracts.dialect.regenerate", description=__doc__)
    ap.add_argument("--check", action="store_true", help="exit 1 if the committed file differs")
    args = ap.parse_args(argv)
    data = generate()
    if args.check:
        same = GENERATED_PATH.is_file() and GENERATED_PATH.read_bytes() == data
        print(f"{GENERATED_PATH}: {'up to date' if same else 'DIFFERS from a fresh generation'}")
        return 0 if same else 1
    GENERATED_PATH.parent.mkdir(exist_ok=True)
    GENERATED_PATH.write_bytes(data)
    print(f"wrote {GENERATED_PATH} ({len(data)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

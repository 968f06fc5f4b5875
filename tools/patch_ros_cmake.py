"""Point the ROS wheels' exported CMake files at this venv's Python and numpy headers.

The wheels are built in a manylinux container and hard-code its include paths
(/opt/python/cp311-cp311/...); CMake's generate step fails on paths that do not
exist, so rosidl's Python generator cannot build our interfaces without this.
Idempotent: files already pointing at real paths are left alone.
"""
import pathlib
import sys
import sysconfig

import numpy

BUILD_PREFIX = "/opt/python/cp311-cp311"
REPLACEMENTS = (
    (f"{BUILD_PREFIX}/lib/python3.11/site-packages/numpy/_core/include", numpy.get_include()),
    (f"{BUILD_PREFIX}/include/python3.11", sysconfig.get_paths()["include"]),
)


def main() -> int:
    prefix = pathlib.Path(sys.prefix)
    patched = 0
    for cmake_file in (prefix / "share").glob("*/cmake/*.cmake"):
        text = cmake_file.read_text()
        new = text
        for old, real in REPLACEMENTS:
            new = new.replace(old, real)
        if new != text:
            cmake_file.write_text(new)
            patched += 1
    print(f"patched {patched} CMake files under {prefix}/share")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The ctypes structures of formation_client.layouts against the layout table of ipc-types
(`formation layout --json`): names, iceoryx2 type names, sizes, alignments, and every field's
name, type, offset and size. Usage: python test_layout.py FORMATION_PROGRAM"""

import ctypes
import json
import subprocess
import sys

from formation_client import layouts

SCALARS = {"u32": ctypes.c_uint32, "u64": ctypes.c_uint64, "f64": ctypes.c_double}


def ctype_of(name):
    if name in SCALARS:
        return SCALARS[name]
    if name.endswith("]"):
        inner, n = name[:-1].split("[")
        return ctype_of(inner) * int(n)
    return layouts.BY_NAME[name]


def check(table):
    problems = []
    if table["protocol_version"] != layouts.PROTOCOL_VERSION:
        problems.append(f"protocol v{table['protocol_version']}, the client knows v{layouts.PROTOCOL_VERSION}")
    if table["max_scan_hits"] != layouts.MAX_SCAN_HITS:
        problems.append(f"MAX_SCAN_HITS {table['max_scan_hits']} vs {layouts.MAX_SCAN_HITS}")
    names = [t["name"] for t in table["types"]]
    for extra in sorted(set(layouts.BY_NAME) - set(names)):
        problems.append(f"{extra}: in the client, not in ipc-types")
    for t in table["types"]:
        cls = layouts.BY_NAME.get(t["name"])
        if cls is None:
            problems.append(f"{t['name']}: in ipc-types, not in the client")
            continue
        want_name = None if t["type_name"] == "(embedded)" else t["type_name"]
        if cls.type_name() != want_name:
            problems.append(f"{t['name']}: type name {cls.type_name()!r}, ipc-types {want_name!r}")
        if ctypes.sizeof(cls) != t["size"]:
            problems.append(f"{t['name']}: {ctypes.sizeof(cls)} bytes, ipc-types {t['size']}")
        if ctypes.alignment(cls) != t["align"]:
            problems.append(f"{t['name']}: alignment {ctypes.alignment(cls)}, ipc-types {t['align']}")
        ours = [f[0] for f in cls._fields_]
        theirs = [f["name"] for f in t["fields"]]
        if ours != theirs:
            problems.append(f"{t['name']}: fields {ours}, ipc-types {theirs}")
            continue
        for (fname, ftype), f in zip(cls._fields_, t["fields"]):
            d = getattr(cls, fname)
            if (d.offset, d.size) != (f["offset"], f["size"]):
                problems.append(f"{t['name']}.{fname}: offset {d.offset} size {d.size}, ipc-types {f['offset']} {f['size']}")
            want = ctype_of(f["type"])
            if ftype is not want and not (
                issubclass(ftype, ctypes.Array) and issubclass(want, ctypes.Array)
                and ftype._type_ is want._type_ and ftype._length_ == want._length_
            ):
                problems.append(f"{t['name']}.{fname}: {ftype.__name__}, ipc-types {f['type']}")
    return problems


def main():
    out = subprocess.run([sys.argv[1], "layout", "--json"], check=True, capture_output=True, text=True).stdout
    table = json.loads(out)
    problems = check(table)
    # and the check can fail: a table with one offset moved is refused
    moved = json.loads(out)
    moved["types"][3]["fields"][2]["offset"] += 8
    assert check(moved), "a moved offset went unnoticed"
    for p in problems:
        print(f"layout mismatch: {p}", file=sys.stderr)
    print(f"{len(table['types'])} types checked, {len(problems)} mismatches")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

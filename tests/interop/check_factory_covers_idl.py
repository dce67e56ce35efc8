#!/usr/bin/env python3
"""Fails unless sample_factory.h sets every field of every struct in idl/.

The cross-vendor test compares fully populated samples byte for byte; a field
the factory forgets stays at its default on both sides and would compare
equal without ever being exercised. Usage: check_factory_covers_idl.py IDL_DIR FACTORY_H
"""
import pathlib
import re
import sys


def idl_structs(idl_dir):
    structs = {}
    for path in sorted(pathlib.Path(idl_dir).rglob("*.idl")):
        text = re.sub(r"//[^\n]*", "", path.read_text())
        for name, body in re.findall(r"struct\s+(\w+)\s*\{([^}]*)\}", text):
            fields = []
            for decl in body.split(";"):
                decl = re.sub(r"@\w+", "", decl).strip()
                if decl:
                    fields.append(re.findall(r"(\w+)\s*$", decl)[0])
            structs[name] = fields
    return structs


def main():
    structs = idl_structs(sys.argv[1])
    factory = pathlib.Path(sys.argv[2]).read_text()
    missing = []
    for name, fields in structs.items():
        match = re.search(r"void Fill\(msg::" + name + r"& (\w+)\) \{(.*?)\n  \}", factory, re.S)
        if not match:
            missing.append(f"{name}: no Fill() in the factory")
            continue
        var, body = match.groups()
        for field in fields:
            if not re.search(r"\b" + var + r"\." + field + r"\(", body):
                missing.append(f"{name}.{field}: never set")
    print(f"{len(structs)} structs, {sum(len(f) for f in structs.values())} fields checked")
    for line in missing:
        print("MISSING", line)
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())

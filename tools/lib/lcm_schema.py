"""JSON Schemas of the LCM message types, made from lcmtypes/*.lcm at build time (the build runs
`lcm_schema.py --out DIR FILE.lcm...`), one DIR/PACKAGE.TYPE.json per struct: the schemas of the
MCAP files (tools/lcm2mcap) and of the Foxglove channels (pendulum-web). A new field in a .lcm
file is in the schema at the next build, with its comment as its description; nothing else
names the fields.

The JSON form of a message (lcm_json.py) follows LCM's types: integers as integers, float and
double as numbers, string as string, boolean as boolean, a byte array as one base64 string
(Foxglove's convention for bytes in JSON), other arrays as arrays (fixed sizes as minItems and
maxItems). The struct's constants are kept as the annotation `x-lcm-constants`.

Only the standard library: the build runs it with the system Python.
"""
import argparse
import json
import os
import re
import sys

PRIMITIVE = {
    "int8_t": {"type": "integer", "minimum": -2 ** 7, "maximum": 2 ** 7 - 1},
    "int16_t": {"type": "integer", "minimum": -2 ** 15, "maximum": 2 ** 15 - 1},
    "int32_t": {"type": "integer", "minimum": -2 ** 31, "maximum": 2 ** 31 - 1},
    "int64_t": {"type": "integer", "minimum": -2 ** 63, "maximum": 2 ** 63 - 1},
    "byte": {"type": "integer", "minimum": 0, "maximum": 255},
    "float": {"type": "number"},
    "double": {"type": "number"},
    "string": {"type": "string"},
    "boolean": {"type": "boolean"},
}
DIALECT = "https://json-schema.org/draft/2020-12/schema"


class LcmSyntaxError(ValueError):
    pass


_TOKEN = re.compile(r"""
    (?P<comment>//[^\n]*)
  | (?P<block>/\*.*?\*/)
  | (?P<ws>\s+)
  | (?P<word>[A-Za-z_][A-Za-z0-9_.]*)
  | (?P<number>-?(?:0[xX][0-9a-fA-F]+|[0-9]+(?:\.[0-9]*)?(?:[eE][-+]?[0-9]+)?))
  | (?P<punct>[{};\[\],=])
""", re.S | re.X)


def _tokens(text, path):
    """(kind, value, line, comment-before) tuples; comments are attached to the next token."""
    pos, line, pending = 0, 1, []
    out = []
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise LcmSyntaxError(f"{path}:{line}: unexpected {text[pos]!r}")
        kind = m.lastgroup
        val = m.group(kind)
        if kind == "comment" and out and out[-1][2] == line:
            pass  # a comment after a declaration, on its line: not the next one's
        elif kind == "comment":
            pending.append(val[2:].strip())
        elif kind == "block":
            pending.append(" ".join(l.strip(" */") for l in val[2:-2].splitlines()).strip())
        elif kind == "ws":
            # A blank line ends the comment that belongs to the next declaration.
            if val.count("\n") > 1:
                pending = []
        else:
            out.append((kind, val, line, " ".join(p for p in pending if p)))
            pending = []
        line += val.count("\n")
        pos = m.end()
    return out


def parse(text, path="<lcm>"):
    """The structs of one .lcm file: [{"package", "name", "comment", "fields": [{"name",
    "type", "dims", "comment"}], "constants": {NAME: value}}]."""
    toks = _tokens(text, path)
    i, package, structs = 0, "", []

    def expect(value):
        nonlocal i
        if i >= len(toks) or toks[i][1] != value:
            got = toks[i][1] if i < len(toks) else "the end"
            ln = toks[i][2] if i < len(toks) else "?"
            raise LcmSyntaxError(f"{path}:{ln}: expected {value!r}, got {got!r}")
        i += 1

    def word():
        nonlocal i
        if i >= len(toks) or toks[i][0] != "word":
            ln = toks[i][2] if i < len(toks) else "?"
            raise LcmSyntaxError(f"{path}:{ln}: expected a name")
        i += 1
        return toks[i - 1]

    while i < len(toks):
        _, val, ln, comment = toks[i]
        if val == "package":
            i += 1
            package = word()[1]
            expect(";")
        elif val == "struct":
            i += 1
            name = word()[1]
            expect("{")
            s = {"package": package, "name": name, "comment": comment, "fields": [],
                 "constants": {}}
            while i < len(toks) and toks[i][1] != "}":
                kind, v, ln, fcomment = toks[i]
                if v == "const":
                    i += 1
                    typ = word()[1]
                    while True:
                        cname = word()[1]
                        expect("=")
                        num = toks[i][1]
                        i += 1
                        s["constants"][cname] = float(num) if typ in ("float", "double") else \
                            int(num, 0)
                        if toks[i][1] == ",":
                            i += 1
                            continue
                        expect(";")
                        break
                    continue
                typ = word()[1]
                fname = word()[1]
                dims = []
                while toks[i][1] == "[":
                    i += 1
                    d = toks[i][1]
                    i += 1
                    dims.append(int(d) if d.isdigit() else d)
                    expect("]")
                expect(";")
                s["fields"].append({"name": fname, "type": typ, "dims": dims,
                                    "comment": fcomment})
            expect("}")
            structs.append(s)
        else:
            raise LcmSyntaxError(f"{path}:{ln}: expected 'package' or 'struct', got {val!r}")
    return structs


def full_name(s):
    return f"{s['package']}.{s['name']}" if s["package"] else s["name"]


def _field_schema(f, package, known):
    t = f["type"]
    if t in PRIMITIVE:
        item = dict(PRIMITIVE[t])
    else:
        ref = t if "." in t or not package else f"{package}.{t}"
        if ref not in known:
            raise LcmSyntaxError(f"field {f['name']}: unknown type {t}")
        item = {"$ref": f"#/$defs/{ref}"}
    dims = f["dims"]
    if t == "byte" and dims:
        # The innermost byte array is one base64 string (Foxglove's JSON convention).
        item = {"type": "string", "contentEncoding": "base64"}
        dims = dims[:-1]
        last = f["dims"][-1]
        size = f"{last} bytes" if isinstance(last, int) else f"{last} bytes (field {last})"
    for d in reversed(dims):
        item = {"type": "array", "items": item}
        if isinstance(d, int):
            item["minItems"] = item["maxItems"] = d
    text = f["comment"]
    if t == "byte" and f["dims"]:
        text = (text + " " if text else "") + f"({size}, base64)"
    if text:
        item = dict(item, description=text)
    return item


def _object_schema(s, known):
    props = {f["name"]: _field_schema(f, s["package"], known) for f in s["fields"]}
    out = {"type": "object", "title": full_name(s)}
    if s["comment"]:
        out["description"] = s["comment"]
    out.update({"properties": props, "required": [f["name"] for f in s["fields"]],
                "additionalProperties": False})
    if s["constants"]:
        out["x-lcm-constants"] = s["constants"]
    return out


def schemas(structs):
    """{full name: JSON Schema} of every struct, each whole (the structs it uses in $defs)."""
    known = {full_name(s): s for s in structs}
    out = {}
    for name, s in known.items():
        sch = {"$schema": DIALECT}
        sch.update(_object_schema(s, known))
        deps, todo = {}, [s]
        while todo:
            cur = todo.pop()
            for f in cur["fields"]:
                t = f["type"]
                if t in PRIMITIVE:
                    continue
                ref = t if "." in t or not cur["package"] else f"{cur['package']}.{t}"
                if ref not in deps:
                    deps[ref] = _object_schema(known[ref], known)
                    todo.append(known[ref])
        if deps:
            sch["$defs"] = deps
        out[name] = sch
    return out


def main(argv):
    p = argparse.ArgumentParser(description="JSON Schemas of LCM types (one file per struct)")
    p.add_argument("--out", required=True, help="folder for PACKAGE.TYPE.json")
    p.add_argument("files", nargs="+", help=".lcm files")
    a = p.parse_args(argv)
    structs = []
    for path in a.files:
        with open(path) as fh:
            structs += parse(fh.read(), path)
    os.makedirs(a.out, exist_ok=True)
    for name, sch in schemas(structs).items():
        path = os.path.join(a.out, name + ".json")
        text = json.dumps(sch, indent=1, sort_keys=False) + "\n"
        # Rewritten only when changed: what depends on it is not rebuilt for nothing.
        try:
            with open(path) as fh:
                if fh.read() == text:
                    continue
        except FileNotFoundError:
            pass
        with open(path + ".tmp", "w") as fh:
            fh.write(text)
        os.replace(path + ".tmp", path)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except LcmSyntaxError as e:
        print(f"lcm_schema: {e}", file=sys.stderr)
        sys.exit(1)

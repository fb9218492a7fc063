"""The longest C functions of some folders, counted from the signature's line to the closing
brace (universal-ctags' line and end fields), longest first: what issue 23's "none over 60
lines" is measured with.

    python3 tools/lib/longest_functions.py [--most 10] [FOLDER...]   (default daemon common plant_sim)
"""
import argparse
import subprocess


def functions(folders):
    out = subprocess.run(["ctags", "--languages=C", "--c-kinds=f", "--fields=+ne", "-f", "-", "-R",
                          *folders], capture_output=True, text=True, check=True).stdout
    rows = []
    for line in out.splitlines():
        parts = line.split("\t")
        fields = dict(p.split(":", 1) for p in parts[3:] if ":" in p)
        if "line" in fields and "end" in fields:
            n = int(fields["end"]) - int(fields["line"]) + 1
            rows.append((n, parts[1], int(fields["line"]), parts[0]))
    return sorted(rows, reverse=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folders", nargs="*", default=["daemon", "common", "plant_sim"])
    p.add_argument("--most", type=int, default=10)
    a = p.parse_args()
    for n, path, line, name in functions(a.folders)[:a.most]:
        print(f"{n:5d}  {path}:{line}  {name}")


if __name__ == "__main__":
    main()

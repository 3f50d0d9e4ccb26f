#!/usr/bin/env python3
"""The shape of the house, measured the same way every time (issue 20).

    python3 bench/house.py [ROOT]        # ROOT: a checkout (default: this one)

Over `ROOT/crates/*/src/**/*.rs`, with comments, strings and char literals blanked first:
- functions longer than 100 and 150 lines (from the `fn` line to its closing brace), the
  longest listed, `#[cfg(test)]` modules left out;
- public items per crate: `pub` fns, types (struct, enum, trait, type), consts and statics,
  `pub mod`, `pub use` lines and `pub` fields (a `pub` name followed by `:` inside a struct
  or enum body); `pub(crate)` and the like are not public.

No dependency beyond Python 3. The numbers are a measure, not a test.
"""

import re
import sys
from pathlib import Path


def blank(src: str) -> str:
    """Comments, strings and char literals replaced by spaces, newlines kept."""
    out = []
    i, n = 0, len(src)
    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif src.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if src.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif src.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', src[i:i + 10]) and (i == 0 or not (src[i - 1].isalnum() or src[i - 1] == "_")):
            m = re.match(r'r(#*)"', src[i:])
            close = '"' + m.group(1)
            j = src.find(close, i + len(m.group(0)))
            j = n if j < 0 else j + len(close)
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            j = min(j + 1, n)
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == "'":
            m = re.match(r"'(\\.[^']*|[^\\'])'", src[i:])
            if m:
                out.append(" " * len(m.group(0)))
                i += len(m.group(0))
            else:  # a lifetime
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def matching(text: str, open_at: int) -> int:
    depth = 0
    for j in range(open_at, len(text)):
        if text[j] == "{":
            depth += 1
        elif text[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(text) - 1


def without_test_modules(text: str) -> str:
    for m in list(re.finditer(r"#\[cfg\(test\)\]\s*(pub\s+)?mod\s+\w+\s*\{", text)):
        start = m.end() - 1
        end = matching(text, start)
        text = text[:start] + re.sub(r"[^\n]", " ", text[start:end + 1]) + text[end + 1:]
    return text


FN = re.compile(r"\bfn\s+(\w+)")


def functions(text: str):
    for m in FN.finditer(text):
        brace = text.find("{", m.end())
        semi = text.find(";", m.end())
        if brace < 0 or (0 <= semi < brace):
            continue  # a declaration without a body
        end = matching(text, brace)
        first = text.count("\n", 0, m.start()) + 1
        last = text.count("\n", 0, end) + 1
        yield m.group(1), first, last - first + 1


PUB_ITEM = re.compile(r"^\s*pub\s+(?:unsafe\s+|const\s+(?=fn)|async\s+|extern\s+\"C\"\s+)*(fn|struct|enum|trait|type|const|static|mod|use)\b", re.M)
PUB_FIELD = re.compile(r"^\s*pub\s+(\w+)\s*:", re.M)


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    long_fns = []
    per_crate = {}
    for path in sorted(root.glob("crates/*/src/**/*.rs")):
        crate = path.relative_to(root).parts[1]
        text = without_test_modules(blank(path.read_text(encoding="utf-8")))
        for name, line, length in functions(text):
            if length > 100:
                long_fns.append((length, f"{path.relative_to(root)}:{line} {name}"))
        counts = per_crate.setdefault(crate, {})
        for m in PUB_ITEM.finditer(text):
            kind = m.group(1)
            kind = "type" if kind in ("struct", "enum", "trait", "type") else kind
            kind = "const" if kind in ("const", "static") else kind
            counts[kind] = counts.get(kind, 0) + 1
        counts["field"] = counts.get("field", 0) + len(PUB_FIELD.findall(text))
    long_fns.sort(reverse=True)
    over150 = [f for f in long_fns if f[0] > 150]
    print(f"functions over 150 lines: {len(over150)}; over 100 lines: {len(long_fns)}")
    for length, where in long_fns[:15]:
        print(f"  {length:4d}  {where}")
    kinds = ["fn", "type", "const", "mod", "use", "field"]
    print("\npublic items per crate: " + " ".join(f"{k:>6}" for k in kinds))
    total = {k: 0 for k in kinds}
    for crate in sorted(per_crate):
        c = per_crate[crate]
        print(f"  {crate:24s}" + "".join(f"{c.get(k, 0):7d}" for k in kinds))
        for k in kinds:
            total[k] += c.get(k, 0)
    print(f"  {'all':24s}" + "".join(f"{total[k]:7d}" for k in kinds))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Fails if a crate's modules import each other in a circle.

For every library and binary crate of the workspace, the graph has a node per module (file) and an
edge a -> b when a's source names b through `crate::...`, `super::...`, `self::...` or a bare path
into one of a's own submodules. The module's own parent chain does not count as an edge
(`super::Thing` from a child names what owns it), but a parent naming a child does. A cycle in
that graph is an import circle: printed, exit 1.
"""
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def crate_roots():
    for toml in ROOT.rglob("Cargo.toml"):
        if "target" in toml.parts or toml.parent == ROOT:
            continue
        src = toml.parent / "src"
        for root in ("lib.rs", "main.rs"):
            if (src / root).exists():
                yield toml.parent.relative_to(ROOT), src / root
        for b in sorted((src / "bin").glob("*.rs")) if (src / "bin").exists() else []:
            yield toml.parent.relative_to(ROOT), b


def strip(text):
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r'"(?:\\.|[^"\\])*"', '""', text)


def modules(root_file):
    """Module path (tuple) -> file, from `mod x;` declarations."""
    out = {(): root_file}
    stack = [((), root_file)]
    while stack:
        path, f = stack.pop()
        text = strip(f.read_text())
        if f.name in ("lib.rs", "main.rs", "mod.rs") or f.parent.name == "bin":
            base = f.parent
        else:
            base = f.parent / f.stem
        for m in re.finditer(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([a-z_0-9]+)\s*;", text, re.M):
            name = m.group(1)
            for cand in (base / f"{name}.rs", base / name / "mod.rs"):
                if cand.exists():
                    out[path + (name,)] = cand
                    stack.append((path + (name,), cand))
                    break
    return out


def resolve(mods, path):
    """The longest module prefix of `path` that is a module."""
    for i in range(len(path), -1, -1):
        if tuple(path[:i]) in mods:
            return tuple(path[:i])
    return ()


def edges(mods):
    g = {m: set() for m in mods}
    for m, f in mods.items():
        text = strip(f.read_text())
        # Inline `mod tests { ... }` blocks import their parent by design.
        text = re.sub(r"#\[cfg\(test\)\]\s*mod\s+\w+\s*\{.*", "", text, flags=re.S)
        refs = []
        for u in re.finditer(r"\b(crate|super|self)((?:::[A-Za-z_0-9]+)+)", text):
            head, rest = u.group(1), [p for p in u.group(2).split("::") if p]
            if head == "crate":
                target = rest
            elif head == "self":
                target = list(m) + rest
            else:
                base = list(m)
                base = base[:-1]
                while rest and rest[0] == "super":
                    base = base[:-1]
                    rest = rest[1:]
                target = base + rest
            refs.append(target)
        # `use {a, b}` groups: crate::x::{y, z}
        for u in re.finditer(r"\b(crate|super)((?:::[a-z_0-9]+)*)::\{([^}]*)\}", text):
            head, pre = u.group(1), [p for p in u.group(2).split("::") if p]
            base = pre if head == "crate" else list(m)[:-1] + pre
            for item in u.group(3).split(","):
                first = item.strip().split("::")[0].strip()
                if first:
                    refs.append(base + [first])
        # Bare paths into a child module: `child::thing`.
        for name in {p[-1] for p in mods if p and p[:-1] == m}:
            if re.search(rf"(?<![:\w]){name}::", text):
                refs.append(list(m) + [name])
        for target in refs:
            t = resolve(mods, target)
            if t == m or m[: len(t)] == t:  # itself, or one of its ancestors
                continue
            g[m].add(t)
    return g


def cycles(g):
    found, color, stack = [], {}, []

    def visit(v):
        color[v] = 1
        stack.append(v)
        for w in sorted(g[v]):
            if color.get(w) == 1:
                found.append(stack[stack.index(w):] + [w])
            elif not color.get(w):
                visit(w)
        stack.pop()
        color[v] = 2

    for v in sorted(g):
        if not color.get(v):
            visit(v)
    return found


def main():
    bad = 0
    for crate, root in crate_roots():
        mods = modules(root)
        for c in cycles(edges(mods)):
            bad += 1
            names = " -> ".join("::".join(p) or "(crate root)" for p in c)
            print(f"error: import circle in {crate} ({root.name}): {names}", file=sys.stderr)
    if bad:
        return 1
    print("module_cycles: no import circle")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Circles between the files of a Rust crate: file A depends on file B when A names an item that B
defines (through a `use` declaration or a `crate::`/`super::`/`self::` path in its code).

    python tests/rust_module_cycles.py [SRC_DIR ...]     # default: the crates of rust/

prints each circle found (as `a.rs -> b.rs -> a.rs`) and exits 1 when there is one, 0 otherwise;
`--graph` prints every edge too.

How a name is resolved. The file's `use` declarations and paths are followed from the crate root
(`crate`), the file's module (`self`, a child module's name) or its parent (`super`), segment by
segment, to the module that holds the item; the item belongs to the file of that module that
defines it (`struct`/`enum`/`fn`/`const`/... NAME anywhere in the file). A name a module only
re-exports (`pub use x::Y`), or imports for its child modules only, is followed to where it is
defined: such a `use` is not a dependency of its own file unless that file's code names `Y`. A name found in neither (an
item a macro generates, such as the rules `modes!` registers) is looked for in the module's child
files. `mod x;` declarations are not dependencies. Code in inline `#[cfg(test)] mod tests { .. }`
blocks counts like any other: a test of a lower file that imports a higher one is a circle too.
Comments, strings and character literals are removed before anything is read, and the paths in
the bodies of `macro_rules!` definitions are not followed (they are resolved where the macro is
expanded); names a file imports count wherever its text uses them, macro bodies included.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

ITEM_KINDS = r"(?:struct|enum|union|trait|type|fn|const|static|mod|macro_rules!)"
DEF_RE = re.compile(rf"\b{ITEM_KINDS}\s+(?:r#)?([A-Za-z_]\w*)")
INLINE_MOD_RE = re.compile(r"\bmod\s+([A-Za-z_]\w*)\s*\{")
USE_RE = re.compile(r"(?:^|(?<=[;{}\]\s]))(pub(?:\s*\([^)]*\))?\s+)?use\s+([^;]*);", re.S)
PATH_RE = re.compile(r"(?<![\w:])(\$?[A-Za-z_]\w*)((?:\s*::\s*[A-Za-z_]\w*)+)")


def strip_code(text: str) -> str:
    """The text with comments, string and char literals blanked (newlines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif (m := re.match(r'(?:b?r(#*)")', text[i:])) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            end = '"' + m.group(1)
            j = text.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'" and (m := re.match(r"'(?:\\(?:u\{[0-9a-fA-F]+\}|x[0-9a-fA-F]{2}|.)|[^\\'])'", text[i:])):
            out.append("' '")
            i += m.end()
        else:
            out.append(c)
            i += 1
    return "".join(out)


def without_macro_rules(code: str) -> str:
    """The code with the bodies of its `macro_rules!` definitions blanked: their paths are
    resolved where the macro is expanded, which a reader of text does not follow."""
    out, pos = [], 0
    for m in re.finditer(r"\bmacro_rules!\s*[A-Za-z_]\w*\s*\{", code):
        if m.start() < pos:
            continue
        close = matching_brace(code, m.end() - 1)
        out.append(code[pos : m.end()])
        out.append("\n" * code.count("\n", m.end(), close))
        pos = close
    out.append(code[pos:])
    return "".join(out)


def split_top(s: str) -> list[str]:
    """`a, b::{c, d}, e` split at the commas outside braces."""
    parts, depth, cur = [], 0, []
    for ch in s:
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def expand_use(tree: str, prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], str]]:
    """A use tree as (path, local name) leaves; a glob's name is `*`, `self` names the module."""
    tree = " ".join(tree.split())
    if tree.startswith("::"):
        tree = tree[2:]
    m = re.fullmatch(r"(.*?)\{(.*)\}", tree)
    if m:
        head = [s for s in m.group(1).replace(" ", "").split("::") if s]
        out = []
        for part in split_top(m.group(2)):
            out += expand_use(part, prefix + tuple(head))
        return out
    alias = None
    if " as " in tree:
        tree, alias = (s.strip() for s in tree.split(" as ", 1))
    segs = tuple(s for s in tree.replace(" ", "").split("::") if s)
    if segs == ("self",):
        return [(prefix, alias or (prefix[-1] if prefix else "self"))]
    path = prefix + segs
    if not path:
        return []
    return [(path, alias or path[-1])]


@dataclass
class Unit:
    """One file of the crate, or an inline module inside one."""

    file: Path
    module: tuple[str, ...]
    code: str  # comments and literals removed
    inline: dict[str, Unit] = field(default_factory=dict)
    defs: set[str] = field(default_factory=set)
    uses: list[tuple[tuple[str, ...], str, bool]] = field(default_factory=list)  # (path, name, pub)
    body: str = ""  # the code without its use declarations


def matching_brace(code: str, open_at: int) -> int:
    depth = 0
    for j in range(open_at, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(code) - 1


def parse_unit(file: Path, module: tuple[str, ...], code: str) -> Unit:
    u = Unit(file, module, code)
    # Inline modules (`mod tests { .. }`): units of their own, cut out of this one's code.
    own, pos = [], 0
    while (m := INLINE_MOD_RE.search(code, pos)) is not None:
        close = matching_brace(code, m.end() - 1)
        own.append(code[pos : m.start()])
        name = m.group(1)
        u.inline[name] = parse_unit(file, module + (name,), code[m.end() : close])
        own.append("\n" * code.count("\n", m.start(), close + 1))
        pos = close + 1
    own.append(code[pos:])
    own_code = "".join(own)
    u.defs = set(DEF_RE.findall(own_code)) | set(u.inline)
    body = []
    pos = 0
    for m in USE_RE.finditer(own_code):
        for path, name in expand_use(m.group(2)):
            u.uses.append((path, name, bool(m.group(1))))
        body.append(own_code[pos : m.start()])
        pos = m.end()
    body.append(own_code[pos:])
    u.body = "".join(body)
    return u


class Crate:
    def __init__(self, src: Path):
        self.src = src
        self.units: dict[tuple[str, ...], Unit] = {}  # every module, inline ones included
        self.files: dict[tuple[str, ...], Unit] = {}  # file modules only
        for f in sorted(src.rglob("*.rs")):
            rel = f.relative_to(src).with_suffix("")
            parts = rel.parts
            if parts in (("lib",), ("main",)):
                module: tuple[str, ...] = ()
            elif parts[-1] == "mod":
                module = parts[:-1]
            else:
                module = parts
            u = parse_unit(f, module, strip_code(f.read_text()))
            self.files[module] = u
            self._register(u)

    def _register(self, u: Unit) -> None:
        self.units[u.module] = u
        for child in u.inline.values():
            self._register(child)

    def is_module(self, path: tuple[str, ...]) -> bool:
        return path in self.units

    def absolute(self, unit: Unit, path: tuple[str, ...]) -> tuple[str, ...] | None:
        """`path` as written in `unit`, from the crate root; None for another crate's."""
        head, rest = path[0], path[1:]
        if head in ("crate", "$crate"):
            return rest
        if head == "self":
            return unit.module + rest
        if head == "super":
            base = unit.module
            while path and path[0] == "super":
                base, path = base[:-1], path[1:]
            return base + path
        if self.is_module(unit.module + (head,)):
            return unit.module + path
        for used, name, _ in unit.uses:
            if name == head and used[0] in ("crate", "$crate", "self", "super"):
                # A name brought in by an earlier `use` (a module: `use super::qp;` then `qp::f`).
                base = self.absolute(unit, used)
                return None if base is None else base + rest
        return None

    def resolve(self, path: tuple[str, ...], seen: frozenset = frozenset()) -> set[tuple[str, ...]]:
        """The file modules defining what the absolute `path` names (empty: nothing local)."""
        if path in seen:
            return set()
        seen = seen | {path}
        cur: tuple[str, ...] = ()
        for i, seg in enumerate(path):
            if self.is_module(cur + (seg,)):
                cur = cur + (seg,)
                continue
            return self._item(cur, seg, seen)
        return {self.file_of(cur)}  # the path names a module

    def _item(
        self, module: tuple[str, ...], name: str, seen: frozenset, guess: bool = True
    ) -> set[tuple[str, ...]]:
        """The files defining item `name` of `module`; with `guess` False, empty unless the module
        defines or imports it."""
        unit = self.units.get(module)
        if unit is None:
            return set()
        if name in unit.defs:
            return {self.file_of(module)}
        out: set[tuple[str, ...]] = set()
        for used, local, _ in unit.uses:
            absolute = self.absolute(unit, used)
            if absolute is None:
                continue
            if local == name:
                out |= self.resolve(absolute, seen)
            elif local == "*" and self.is_module(absolute):
                out |= self._item(absolute, name, seen, guess=False)
        if out or not guess:
            return out
        # Generated by a macro (e.g. `pub use $module::$rule;`): a child file that defines it.
        for m, u in self.files.items():
            if m[:-1] == module and m and name in u.defs:
                out.add(m)
        return out or {self.file_of(module)}

    def file_of(self, module: tuple[str, ...]) -> tuple[str, ...]:
        while module not in self.files:
            module = module[:-1]
        return module

    def edges(self) -> dict[tuple[str, ...], set[tuple[str, ...]]]:
        graph: dict[tuple[str, ...], set[tuple[str, ...]]] = {m: set() for m in self.files}
        for unit in self.units.values():
            src = self.file_of(unit.module)
            targets: set[tuple[str, ...]] = set()
            words = set(re.findall(r"[A-Za-z_]\w*", unit.body))
            for used, name, _ in unit.uses:
                absolute = self.absolute(unit, used)
                if absolute is None:
                    continue
                if name == "*":
                    # A glob (`use super::*`): the names of the body it defines or imports.
                    if self.is_module(absolute):
                        for word in words:
                            targets |= self._item(absolute, word, frozenset(), guess=False)
                    continue
                if self.is_module(absolute) and self.file_of(absolute) == absolute:
                    continue  # a module brought into scope: its uses below (`qp::f`) count
                if name not in words:
                    continue  # a re-export, or a name brought in for the child modules only
                targets |= self.resolve(absolute)
            for m in PATH_RE.finditer(without_macro_rules(unit.body)):
                path = (m.group(1),) + tuple(s.strip() for s in m.group(2).split("::") if s.strip())
                absolute = self.absolute(unit, path)
                if absolute is not None:
                    targets |= self.resolve(absolute)
            graph[src] |= targets - {src}
        return graph


def cycles(graph: dict) -> list[tuple[list, list]]:
    """The circles of a graph: one per strongly connected component of more than one node, as
    (its nodes, a shortest path around it from its first node)."""
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]

    def connect(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(comp)

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            connect(v)
    out = []
    for comp in comps:
        members = set(comp)
        start = min(comp)
        # Breadth-first from `start` back to itself within the component.
        prev, frontier, found = {start: None}, [start], None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & members):
                    if w == start:
                        found = v
                        break
                    if w not in prev:
                        prev[w] = v
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        path, v = [start], found
        while v is not None and v != start:
            path.append(v)
            v = prev[v]
        out.append((sorted(comp), [start] + path[1:][::-1] + [start]))
    return out


def name(crate: Crate, module: tuple[str, ...]) -> str:
    return str(crate.files[module].file.relative_to(crate.src))


def check(src: Path, show_graph: bool = False) -> list[str]:
    """The circles of the crate at `src`, each as `a.rs -> b.rs -> a.rs`, and when more files
    are caught in it, `(one circle among a.rs, b.rs, c.rs)`."""
    crate = Crate(src)
    graph = crate.edges()
    if show_graph:
        for a in sorted(graph):
            for b in sorted(graph[a]):
                print(f"{src}: {name(crate, a)} -> {name(crate, b)}")
    out = []
    for members, around in cycles(graph):
        text = " -> ".join(name(crate, m) for m in around)
        if len(members) > len(around) - 1:
            text += f" (one circle among {', '.join(name(crate, m) for m in members)})"
        out.append(text)
    return out


def main(argv: list[str]) -> int:
    show = "--graph" in argv
    dirs = [Path(a) for a in argv if a != "--graph"]
    if not dirs:
        root = Path(__file__).resolve().parent.parent / "rust"
        dirs = [d / "src" for d in sorted(root.iterdir()) if (d / "src").is_dir()]
    bad = 0
    for d in dirs:
        found = check(d, show)
        for c in found:
            print(f"{d}: circle: {c}")
        bad += len(found)
        if not found:
            print(f"{d}: no circles")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

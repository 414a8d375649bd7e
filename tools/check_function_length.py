#!/usr/bin/env python3
"""Print the library functions longer than a limit; exit 1 if any is not allowed.

A function is a top-level brace block (at namespace scope, or a member
defined inside a class body) whose opening is preceded by a parameter list
`)` (optionally followed by qualifiers such as const, noexcept, override,
-> type, or a constructor's initialiser list).  Its length is the number of
lines from the line holding its signature's name to its closing brace.
Comments, string and character literals are blanked before counting braces.

The allow-list (tools/long_functions.txt by default) names functions still
over the limit, one a line: `path:function  reason`.  Lines starting with #
are comments.  An allowed function that is no longer too long is reported so
the list shrinks.

Usage: check_function_length.py [--limit N] [--allow FILE] [--all] [DIR...]
"""
import argparse
import os
import re
import sys

LIBRARY = ["core", "autodiff", "mesh", "octree", "field", "extract", "optim"]
SOURCE_EXT = (".cpp", ".hpp", ".h", ".cc")


def blank_comments_and_literals(text):
    """Replace comments and literals by spaces, keeping newlines."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "R" and text.startswith('R"', i) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            k = text.find("(", i + 2)
            delim = ")" + text[i + 2:k] + '"'
            j = text.find(delim, k)
            j = n if j < 0 else j + len(delim)
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == '"' or (c == "'" and not (i > 0 and text[i - 1].isalnum())):
            # A quote after an alphanumeric is a digit separator (1'000), not a literal.
            j = i + 1
            while j < n and text[j] != c and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            j = min(j + 1, n)
            out.append(c + " " * (j - i - 2) + c if j - i >= 2 else text[i:j])
            i = j
        else:
            out.append(c)
            i += 1
    return "".join(out)


NAME_BEFORE_PAREN = re.compile(r"([A-Za-z_~][\w:<>~]*(?:operator\s*\S+?)?)\s*\($")
NOT_FUNCTIONS = {"if", "for", "while", "switch", "catch", "return", "sizeof", "decltype", "alignas", "static_assert"}


def signature_name(code, brace):
    """Name of the function whose body opens at `brace`, or None if it is not a function body."""
    head = code[:brace]
    start = max(head.rfind(";"), head.rfind("}"), head.rfind("{")) + 1
    sig = head[start:]
    if ")" not in sig or sig.lstrip().startswith("#"):
        return None, start
    # The parameter list: find the first top-level '(' whose name is not a keyword.
    depth = 0
    for m in re.finditer(r"[()]", sig):
        if m.group() == "(":
            if depth == 0:
                before = sig[:m.start()].rstrip()
                nm = re.search(r"([A-Za-z_~][\w]*(?:::[\w~]+)*|operator\s*[^\s(]+)$", before)
                if nm and nm.group(1).split("::")[-1] not in NOT_FUNCTIONS and not before.endswith("="):
                    name = nm.group(1)
                    if re.search(r"\b(struct|class|enum|union|namespace)\b", before) and not re.search(r"\boperator\b", before):
                        return None, start
                    if before.endswith("]") or "[" in before.split("\n")[-1] and "](" in sig:
                        return None, start
                    return name, start + m.start()
            depth += 1
        else:
            depth -= 1
    return None, start


def functions(path):
    with open(path, encoding="utf-8", errors="replace") as f:
        text = f.read()
    code = blank_comments_and_literals(text)
    # Drop preprocessor lines.
    code = re.sub(r"(?m)^[ \t]*#.*(?:\\\n.*)*$", lambda m: re.sub(r"[^\n]", " ", m.group()), code)
    line_of = []
    line = 1
    for ch in code:
        line_of.append(line)
        if ch == "\n":
            line += 1
    stack = []  # entries: "fn" or "scope" (namespace/class/extern) or "other"
    results = []
    for i, ch in enumerate(code):
        if ch == "{":
            if any(kind == "fn" or kind == "other" for kind, *_ in stack):
                stack.append(("other",))
                continue
            head = code[:i]
            start = max(head.rfind(";"), head.rfind("}"), head.rfind("{")) + 1
            sig = head[start:].strip()
            if re.match(r"^(namespace\b|extern\s+\"|extern\b)", sig) or re.search(r"\b(struct|class|union)\b[^()]*$", sig) \
                    or re.search(r"\b(struct|class|union)\b\s+[\w:]+(\s+final)?\s*(:[^()]*)?$", sig):
                stack.append(("scope",))
                continue
            name, name_pos = signature_name(code, i)
            if name is None:
                stack.append(("other",))
                continue
            stack.append(("fn", name, line_of[min(name_pos, len(code) - 1)]))
        elif ch == "}":
            if not stack:
                continue
            entry = stack.pop()
            if entry[0] == "fn":
                results.append((entry[1], entry[2], line_of[i]))
    return results


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--limit", type=int, default=80, help="most lines a function may have (default 80)")
    ap.add_argument("--allow", default=os.path.join(here, "long_functions.txt"),
                    help="allow-list of functions still over the limit")
    ap.add_argument("--all", action="store_true", help="print every function over the limit, allowed or not")
    ap.add_argument("dirs", nargs="*", help="folders to scan (default: the library folders)")
    args = ap.parse_args()

    allowed = set()
    if os.path.exists(args.allow):
        with open(args.allow, encoding="utf-8") as f:
            for raw in f:
                entry = raw.split("#", 1)[0].split()
                if raw.lstrip().startswith("#") or not entry:
                    continue
                allowed.add(entry[0])

    dirs = args.dirs or [os.path.join(root, d) for d in LIBRARY]
    too_long, seen_allowed = [], set()
    for d in dirs:
        for dirpath, _, files in os.walk(d):
            for fn in sorted(files):
                if not fn.endswith(SOURCE_EXT):
                    continue
                path = os.path.join(dirpath, fn)
                rel = os.path.relpath(path, root)
                for name, first, last in functions(path):
                    length = last - first + 1
                    if length <= args.limit:
                        continue
                    key = f"{rel}:{name}"
                    if key in allowed:
                        seen_allowed.add(key)
                        if not args.all:
                            continue
                    too_long.append((length, rel, first, name, key in allowed))
    too_long.sort(reverse=True)
    failing = 0
    for length, rel, first, name, ok in too_long:
        print(f"{rel}:{first}: {name} has {length} lines (limit {args.limit}){' [allowed]' if ok else ''}")
        failing += 0 if ok else 1
    for key in sorted(allowed - seen_allowed):
        print(f"note: {key} is in the allow-list but no longer over {args.limit} lines")
    if failing:
        print(f"{failing} function(s) over {args.limit} lines", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

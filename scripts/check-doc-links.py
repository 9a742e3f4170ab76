#!/usr/bin/env python3
"""Check every link of the README, CHANGELOG, examples/README.md and the book (docs/src/).

    python3 scripts/check-doc-links.py

A relative link must name a file of the repository, and its #anchor a heading of that
file (as mdBook and GitHub make anchors: lower case, spaces to '-', other punctuation
dropped). Every chapter in docs/src/ must be in SUMMARY.md and every SUMMARY entry must
exist. Links to the web (http, https, mailto) are not fetched: they are listed with -v.
Exit 1 naming every broken link, 0 when there is none.
"""
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~)")


def prose(text):
    """The text outside fenced and indented code blocks and inline code."""
    out, fenced = [], False
    for line in text.split("\n"):
        if FENCE.match(line.strip()):
            fenced = not fenced
            continue
        if fenced or line.startswith("    ") or line.startswith("\t"):
            continue
        out.append(re.sub(r"`[^`]*`", "", line))
    return "\n".join(out)


def slug(heading):
    h = heading.strip().lower()
    h = re.sub(r"<[^>]+>", "", h)
    h = re.sub(r"[^\w\- ]", "", h)
    return h.replace(" ", "-")


def anchors(path):
    seen, out = {}, set()
    for line in prose(path.read_text()).split("\n"):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            s = slug(m.group(1))
            n = seen.get(s, 0)
            out.add(s if n == 0 else f"{s}-{n}")
            seen[s] = n + 1
    return out


def main():
    verbose = "-v" in sys.argv
    files = [ROOT / "README.md", ROOT / "CHANGELOG.md", ROOT / "examples" / "README.md"]
    files += sorted((ROOT / "docs" / "src").rglob("*.md"))
    broken, external = [], []
    for f in files:
        for target in LINK.findall(prose(f.read_text())):
            if re.match(r"^(https?|mailto):", target):
                external.append((f, target))
                continue
            path, _, anchor = target.partition("#")
            dest = (f.parent / path).resolve() if path else f
            where = f"{f.relative_to(ROOT)}: ({target})"
            if not dest.exists():
                broken.append(f"{where}: no file {path}")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append(f"{where}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    src = ROOT / "docs" / "src"
    listed = {(src / t).resolve() for t in LINK.findall((src / "SUMMARY.md").read_text())}
    for chapter in sorted(src.rglob("*.md")):
        if chapter.name != "SUMMARY.md" and chapter.resolve() not in listed:
            broken.append(f"docs/src/SUMMARY.md: {chapter.relative_to(ROOT)} is not in the book")
    if verbose:
        for f, t in external:
            print(f"external: {f.relative_to(ROOT)}: {t}")
    for b in broken:
        print(b)
    n = sum(len(LINK.findall(prose(f.read_text()))) for f in files)
    print(f"check-doc-links: {n} links in {len(files)} files, {len(broken)} broken")
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())

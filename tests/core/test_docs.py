"""The documentation points at things that exist.

* Every ``docs/method.md §N`` cited in the code (docstrings, comments: any .py file of the
  repository) names a section heading of docs/method.md (``## N. ...`` / ``### N.M ...``);
  a range ``§6-7`` needs every section in it.  A citation of ``method.md`` without the
  ``docs/`` prefix is refused: it meant a file outside the repository.
* Every relative link and image of README.md and docs/*.md names a file of the repository,
  and a ``#anchor`` names a heading of the page it points into.

Plain text checks, no bpy: cheap enough for both Pythons (tests/conftest.py BOTH_PYTHONS).
"""
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
METHOD = os.path.join(ROOT, "docs", "method.md")
#: folders that are not the repository's own code (environments, build and run outputs)
SKIP_DIRS = {"wheels", "dist", "build", "cache", "out", "__pycache__", "node_modules"}

_NUM = r"\d+(?:\.\d+)*"
#: ``docs/method.md`` then one or more ``§N``, ``§N.M`` or ``§A-B``, separated by commas
CITATION = re.compile(rf"docs/method\.md((?:\s*,?\s*§{_NUM}(?:-{_NUM})?)+)")
BARE = re.compile(r"(?<!\w)method\.md")
HEADING = re.compile(rf"^#{{1,6}}\s+({_NUM})\.?\s", re.M)
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HTML_SRC = re.compile(r"<(?:img|a)\b[^>]*?\b(?:src|href)=\"([^\"]+)\"", re.I)


def python_files():
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames if not d.startswith(".") and d not in SKIP_DIRS]
        for f in filenames:
            path = os.path.join(dirpath, f)
            if f.endswith(".py") and path != os.path.abspath(__file__):   # this file quotes the patterns
                yield path


def method_sections(text):
    """Section numbers of the headings of docs/method.md: {"0", "1", "1.1", ...}."""
    return set(HEADING.findall(text))


def cited_sections(group):
    """``" §6-7, §10"`` -> [("§6-7", ["6", "7"]), ("§10", ["10"])]: the sections each item needs."""
    out = []
    for item in re.findall(rf"§({_NUM}(?:-{_NUM})?)", group):
        a, _, b = item.partition("-")
        if not b:
            need = [a]
        elif "." not in a and "." not in b and int(a) <= int(b):
            need = [str(i) for i in range(int(a), int(b) + 1)]
        else:
            need = [a, b]
        out.append(("§" + item, need))
    return out


def slug(heading):
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    s = re.sub(r"[`*_]", "", heading.strip().lower())
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    return {slug(h) for h in re.findall(r"^#{1,6}\s+(.+?)\s*#*$", text, re.M)}


def test_cited_sections_exist_in_docs_method():
    with open(METHOD, encoding="utf-8") as f:
        sections = method_sections(f.read())
    assert {"0", "1", "4.3", "12"} <= sections, sorted(sections)     # the parser reads the file
    bad, n = [], 0
    for path in python_files():
        with open(path, encoding="utf-8") as f:
            text = f.read()
        rel = os.path.relpath(path, ROOT)
        for m in BARE.finditer(text):
            if not text[:m.start()].endswith("docs/"):
                line = text.count("\n", 0, m.start()) + 1
                bad.append(f"{rel}:{line}: cites 'method.md' without 'docs/' (the file is docs/method.md)")
        for m in CITATION.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            for item, need in cited_sections(m.group(1)):
                n += 1
                missing = [s for s in need if s not in sections]
                if missing:
                    bad.append(f"{rel}:{line}: docs/method.md {item}: no section {', '.join(missing)}")
    assert not bad, "\n".join(bad)
    assert n >= 20, f"only {n} citations found: is the pattern still right?"


def test_citation_parser():
    assert cited_sections(" §6-7, §10") == [("§6-7", ["6", "7"]), ("§10", ["10"])]
    assert cited_sections(" §4.3, §5.4") == [("§4.3", ["4.3"]), ("§5.4", ["5.4"])]
    m = CITATION.search("(docs/method.md §10, thesis §8)")
    assert [i for i, _ in cited_sections(m.group(1))] == ["§10"]
    assert method_sections("## 4. Motion\n### 4.3 Sizing\n#### not a number\n") == {"4", "4.3"}
    assert BARE.search("see docs/method.md") and BARE.search("reference/method.md")   # both found;
    assert not BARE.search("our_method.md")                      # docs/ is excused by the test


def link_targets(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    text = re.sub(r"```.*?```", "", text, flags=re.S)          # code blocks are not links
    text = re.sub(r"`[^`\n]*`", "", text)                      # nor inline code
    return LINK.findall(text) + HTML_SRC.findall(text)


def test_readme_and_docs_link_to_existing_files():
    pages = [os.path.join(ROOT, "README.md")] + sorted(
        os.path.join(ROOT, "docs", f) for f in os.listdir(os.path.join(ROOT, "docs")) if f.endswith(".md"))
    bad, n = [], 0
    for page in pages:
        rel_page = os.path.relpath(page, ROOT)
        for target in link_targets(page):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):     # http:, https:, mailto:
                continue
            n += 1
            file_part, _, anchor = target.partition("#")
            dest = os.path.normpath(os.path.join(os.path.dirname(page), file_part)) if file_part else page
            if not dest.startswith(ROOT + os.sep) or not os.path.exists(dest):
                bad.append(f"{rel_page}: link to {target!r}: no such file in the repository")
            elif anchor and dest.endswith(".md") and anchor not in anchors(dest):
                bad.append(f"{rel_page}: link to {target!r}: no heading with that anchor")
    assert not bad, "\n".join(bad)
    assert n >= 5, f"only {n} links found in README.md and docs/: is the pattern still right?"

"""docs/configuration.md is the configuration reference generated from the schema."""

from pathlib import Path

from drilljax.config import config_reference_markdown

README = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
START, END = "<!-- config-reference:start -->", "<!-- config-reference:end -->"


def reference_block() -> str:
    body = config_reference_markdown().split("\n", 1)[1]  # drop its H1 title
    return f"{START}\n# Configuration reference\n{body.rstrip()}\n{END}"


def test_readme_configuration_reference_is_current():
    text = README.read_text()
    assert START in text and END in text
    current = text[text.index(START): text.index(END) + len(END)]
    assert current == reference_block(), "regenerate with: python tests/test_readme.py"


if __name__ == "__main__":
    text = README.read_text()
    new = text[: text.index(START)] + reference_block() + text[text.index(END) + len(END):]
    README.write_text(new)
    print("docs/configuration.md regenerated")


def test_the_readme_python_snippet_runs_and_gives_finite_numbers(capsys, monkeypatch):
    import math
    import re

    root = README.parents[1]
    text = (root / "README.md").read_text()
    snippet = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(root)
    exec(compile(snippet, "README.md", "exec"), {})
    printed = capsys.readouterr().out.split()
    numbers = [float(x.strip("[],")) for x in printed if re.fullmatch(r"[\[\]\-+0-9.e,]+", x) and
               re.search(r"\d", x)]
    assert numbers and all(math.isfinite(x) for x in numbers)

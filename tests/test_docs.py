"""The README's API example runs as written, and every picture it shows exists in the repository."""

import pathlib
import re

ROOT = pathlib.Path(__file__).parent.parent
README = (ROOT / "README.md").read_text()


def test_readme_opens_with_the_two_commands():
    block = re.search(r"```bash\n(.*?)```", README, re.S).group(1).strip().splitlines()
    assert block[0].endswith("jaxbeam simulate --out out/") and block[1].endswith("python -m pytest")
    assert block[1] in (ROOT / ".ci" / "run").read_text()


def test_readme_example_runs():
    code = re.search(r"## Ten lines of API\n\n```python\n(.*?)```", README, re.S).group(1)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - the documented example
    assert namespace["res"].status == "converged"
    assert float(namespace["emu"].max_drift) < 1e-4


def test_every_picture_in_the_readme_exists():
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert pictures
    for rel in pictures:
        assert (ROOT / rel).is_file() and (ROOT / rel).stat().st_size > 0, rel

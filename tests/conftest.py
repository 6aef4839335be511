"""Shared test setup: the repository root on sys.path (tests also run un-installed)."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


import json  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def _every_result_follows_the_schema(tmp_path_factory):
    """After the run: every result JSON a test wrote (any ``*.json`` under pytest's temporary
    directory that carries ``schema_version``) must validate against the shipped
    result.json schema."""
    yield
    try:
        import jsonschema

        from identification.report import schema
    except ImportError:  # the [test] extra not installed: nothing to check with
        return
    from identification.audit.report import schema as audit_schema

    validator = jsonschema.Draft202012Validator(schema())
    audit_validator = jsonschema.Draft202012Validator(audit_schema())  # softplc audit's
    problems = []
    for path in tmp_path_factory.getbasetemp().rglob("*.json"):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict) and "schema_version" in data:
            check = audit_validator if {"loops", "summary"} <= set(data) else validator
            err = next(iter(check.iter_errors(data)), None)
            if err is not None:
                problems.append(f"{path}: {err.message} at {list(err.absolute_path)}")
    if problems:
        pytest.fail("results not following result.schema.json:\n" + "\n".join(problems[:10]))

"""Every registered method's committed reference episodes recompute under today's code and
numerics versions (tests/numerics.py)."""

import pytest

from tests.numerics import check


@pytest.mark.slow
def test_every_method_recomputes_its_reference_episodes(monkeypatch):
    check("methods", monkeypatch)

"""THM-1 and THM-2: the z3 proofs and the drop-a-hypothesis counter-models (proofs/bsa_z3.py).

Each query is one test: ``unsat`` of the negated conclusion is a proof; ``sat`` after
dropping a hypothesis shows the hypothesis is needed (and that the encoding is not
vacuous); ``sat`` of the hypotheses alone shows they are consistent.
"""

from __future__ import annotations

import pytest

pytest.importorskip("z3")

import bsa_z3


@pytest.mark.parametrize(("name", "expected", "thunk"), bsa_z3.queries(),
                         ids=[q[0] for q in bsa_z3.queries()])
def test_z3_query(name, expected, thunk):
    assert thunk() == expected, name


def test_drop_names_are_checked():
    with pytest.raises(ValueError, match="drop"):
        bsa_z3.theorem_1_step("no_such_hypothesis")

"""ReferenceDraft, the speculative draft model, on token lists (no model loaded)."""

from __future__ import annotations

from sgdt.planner.backend import ReferenceDraft


class _Llama:
    _logits_all = False


def test_proposes_what_follows_the_last_tokens_in_the_reference():
    draft = ReferenceDraft(max_ngram_size=3, num_pred_tokens=4)
    draft.reference = [1, 2, 3, 4, 5, 6, 7, 8, 9]
    # the history ends with 2 3 4: the reference goes on with 5 6 7 8
    assert list(draft([50, 51, 2, 3, 4])) == [5, 6, 7, 8]
    # only the last token matches: the longest n-gram found wins, here one token
    assert list(draft([50, 51, 52, 8])) == [9]
    assert list(draft([50, 51, 52, 99])) == []  # nothing to continue from
    assert draft.proposed == 5 and draft.calls == 3


def test_logits_of_every_token_only_while_drafting():
    draft = ReferenceDraft()
    draft.llama = _Llama()
    assert list(draft([1, 2, 3])) == []
    assert draft.llama._logits_all is False  # no draft: one token a step, as without one
    draft.reference = [1, 2, 3, 4]
    assert list(draft([9, 2, 3])) == [4]
    assert draft.llama._logits_all is True  # verifying drafts needs every token's logits

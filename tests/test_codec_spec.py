"""The codec validates by each message's SPEC, so SPEC must name every field."""

import dataclasses

import pytest

from bus.codec import MESSAGE_TYPES


@pytest.mark.parametrize("kind", sorted(MESSAGE_TYPES))
def test_spec_names_every_field_in_order(kind):
    cls = MESSAGE_TYPES[kind]
    assert [f.name for f in dataclasses.fields(cls)] == list(cls.SPEC), kind

"""Immutable pytree dataclasses.

`pytree_dataclass` turns a class into a frozen dataclass registered with JAX. Fields annotated
`static` (via `static_field()`) are structure: hashed, compared, never traced. All other fields
are data leaves (arrays or `None`). New values are made with `.replace(**changes)`, never mutation.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is part of the pytree structure, not a traced leaf."""
    metadata = dict(kwargs.pop("metadata", {}) or {})
    metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Freeze `cls` as a dataclass and register it as a JAX pytree."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)

    def replace(self: T, **changes: Any) -> T:
        return dataclasses.replace(self, **changes)

    cls.replace = replace  # type: ignore[attr-defined]
    return cls


def coerce_enums(obj: Any, **kinds: type) -> None:
    """In a frozen dataclass's `__post_init__`: turn each field's value into its enum (`"full"` spells
    `Formulation.FULL`), so that code comparing by identity never sees a bare string. An unknown value
    raises a ValueError that lists the valid ones."""
    for field, kind in kinds.items():
        value = getattr(obj, field)
        try:
            object.__setattr__(obj, field, kind(value))
        except ValueError:
            raise ValueError(f"{type(obj).__name__}.{field} must be one of {[k.value for k in kind]} (or "
                             f"{kind.__name__}.X), got {value!r}") from None

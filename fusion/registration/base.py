"""The registrator registry, the protocol every registrator follows, and the config factory.

A registrator type is a config model (a :class:`RegistratorConfig` subclass whose ``type`` is
a ``Literal`` of its name) plus a factory ``config -> Registrator``. Built-in types are
registered by explicit imports in :mod:`fusion.registration`; third parties add theirs through
the entry-point group ``fusion.registrators`` (each entry point names a
:class:`RegistratorEntry`; see :mod:`fusion.registry`).

Algorithms never see the config model: the factory turns a config section into a configured
object, so the classical code runs the same from Python, the CLI or a pipeline stage.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from pydantic import ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError

from fusion.config import StrictModel, suggest, validation_to_config_error
from fusion.registry import ConfigEntry, ConfigRegistry
from fusion.types import F64, RegistrationResult, Sim3


class RegistratorConfig(StrictModel):
    """Base of every registrator's options; ``type`` selects the registrator."""

    type: str
    """The registrator type (see `fusion stages register`)."""


class Registrator(Protocol):
    """A configured registration method.

    ``register`` maps ``source`` onto ``target`` starting from ``T_target_source_init`` and
    returns the full transform (the initial one composed with the refinement).
    """

    def register(
        self,
        source: F64,
        target: F64,
        T_target_source_init: Sim3 | None,
        *,
        resolution: float = 1.0,
        seed: int = 0,
    ) -> RegistrationResult:
        """Args: source (N, 3) and target (M, 3) points (target units are the output's);
        the initial similarity source → target (None: no prior; a global method then searches
        widely, a local one starts from the identity); ``resolution``: the characteristic point
        spacing in target units (config distances are multiples of it); ``seed`` for any
        sampling. Returns a RegistrationResult whose ``T_target_source`` includes the initial
        transform."""
        ...


Factory = Callable[[Any], Registrator]


RegistratorEntry = ConfigEntry[RegistratorConfig, Factory]
"""One registry entry: its config model, its factory and a one-line summary."""


REGISTRATORS: ConfigRegistry[RegistratorConfig, Factory] = ConfigRegistry(
    "registrator", group="fusion.registrators"
)
"""Registered registrator types by name; the built-ins register on importing
:mod:`fusion.registration`, plug-ins through the entry-point group ``fusion.registrators``."""


register_registrator = REGISTRATORS.add
"""Add a registrator type: ``register_registrator(name, config_model, factory, summary)``."""


def registry() -> ConfigRegistry[RegistratorConfig, Factory]:
    """The registry with the built-in types and the entry-point plug-ins loaded."""
    return REGISTRATORS


def known_names() -> list[str]:
    """Sorted names of the registered registrator types."""
    return REGISTRATORS.names()


def validate_registrator_config(data: Any) -> RegistratorConfig:
    """Validate one registrator section (a mapping with ``type``) into its config model.

    Raises:
        pydantic.ValidationError: with key paths relative to the section (``max_iterations``),
            or at ``type`` for an unknown name (the message lists the known names).
    """
    if isinstance(data, RegistratorConfig):
        return data
    if not isinstance(data, dict):
        raise ValidationError.from_exception_data(
            "registrator",
            [InitErrorDetails(type="dict_type", loc=(), input=data)],
        )
    name = data.get("type")
    if name not in REGISTRATORS:
        raise ValidationError.from_exception_data(
            "registrator",
            [
                InitErrorDetails(
                    type=PydanticCustomError(
                        "unknown_registrator", "{message}", {"message": REGISTRATORS.unknown(name)}
                    ),
                    loc=("type",),
                    input=name,
                )
            ],
        )
    return REGISTRATORS[str(name)].config.model_validate(data)


def validate_sections(value: Any, handler: Any, *, many: bool) -> Any:
    """Pydantic wrap-validator body for a registrator field (one section or a list of them).

    Errors keep their key path below the field (``fine[0].max_iterations``).
    """
    if value is None and not many:
        return None
    items = value if many else [value]
    if many and not isinstance(value, list):
        return handler(value)  # let pydantic report "expected a list"
    out: list[RegistratorConfig] = []
    errors: list[InitErrorDetails] = []
    for i, item in enumerate(items):
        try:
            out.append(validate_registrator_config(item))
        except ValidationError as exc:
            for err in exc.errors():
                loc = (i, *err["loc"]) if many else tuple(err["loc"])
                etype: Any = err["type"]
                if etype == "extra_forbidden" and isinstance(item, dict):
                    etype = _unknown_key_error(str(err["loc"][-1]), item.get("type"))
                elif etype == "unknown_registrator" or etype not in _PLAIN_ERROR_TYPES:
                    etype = PydanticCustomError(etype, err["msg"])
                errors.append(
                    InitErrorDetails(
                        type=etype, loc=loc, input=err["input"], ctx=err.get("ctx", {})
                    )
                )
    if errors:
        raise ValidationError.from_exception_data("registrator", errors)
    return out if many else out[0]


def _unknown_key_error(key: str, type_name: object) -> PydanticCustomError:
    entry = REGISTRATORS.get(str(type_name))
    fields = list(entry.config.model_fields) if entry is not None else []
    hint = suggest(key, fields) or f" (known keys: {', '.join(fields)})"
    return PydanticCustomError(
        "unknown_key", "unknown key {key}{hint}", {"key": repr(key), "hint": hint}
    )


_PLAIN_ERROR_TYPES = {
    "missing",
    "extra_forbidden",
    "greater_than",
    "greater_than_equal",
    "less_than",
    "less_than_equal",
    "int_type",
    "int_parsing",
    "int_from_float",
    "float_type",
    "float_parsing",
    "bool_type",
    "bool_parsing",
    "string_type",
    "dict_type",
    "list_type",
    "tuple_type",
    "literal_error",
    "too_short",
    "too_long",
    "finite_number",
}


def build_registrator(config: RegistratorConfig | dict[str, Any]) -> Registrator:
    """The configured registrator of a config section (a model or a plain mapping).

    Raises:
        ConfigError: unknown ``type`` (listing the known ones) or invalid options.
    """
    try:
        cfg = validate_registrator_config(config)
    except ValidationError as exc:
        raise validation_to_config_error(exc, RegistratorConfig, file=None) from None
    return REGISTRATORS.lookup(cfg.type, key="type").factory(cfg)

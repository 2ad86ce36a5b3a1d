from __future__ import annotations

import pickle

import pytest

from fusion.errors import (
    EXIT_CODES,
    AlignmentFailed,
    ConfigError,
    FusionError,
    InputError,
    MissingDependency,
    RegistrationFailed,
)


@pytest.mark.parametrize(
    "err",
    [
        InputError("scan.las", "truncated", field="header.point_count", expected="more bytes"),
        ConfigError("expected a positive integer, got -3", file="demo.yaml", key="stages.a.n"),
        AlignmentFailed("no walls", {"cells": 3}),
        RegistrationFailed("fitness 0.1 < 0.5", {"fitness": 0.1}),
        MissingDependency("torch", "learned", "the deepgmr registrator"),
    ],
)
def test_errors_survive_pickling_between_processes(err: FusionError) -> None:
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is type(err)
    assert str(back) == str(err)
    assert back.__dict__ == err.__dict__
    assert back.exit_code == err.exit_code


def test_messages_name_file_field_and_expectation() -> None:
    e = InputError("scan.las", "truncated", field="header.point_count", expected="more bytes")
    assert str(e) == "scan.las: header.point_count: truncated (expected more bytes)"
    assert str(ConfigError("bad", file="/x/demo.yaml", key="a.b")) == "demo.yaml: a.b: bad"
    assert "pip install 'fusion[learned]'" in str(MissingDependency("torch", "learned", "x"))
    assert EXIT_CODES["config"] == 2 and EXIT_CODES["input"] == 3


def test_disk_space_check_refuses_before_writing(tmp_path) -> None:
    from fusion.errors import ResourceError
    from fusion.resources import check_disk_space

    check_disk_space(tmp_path / "new" / "folder", 1024, what="a small file")
    with pytest.raises(ResourceError, match="needs about .* MiB but only"):
        check_disk_space(tmp_path, 10**18, what="an exabyte")
    assert ResourceError("x").exit_code == 7


def test_optional_import_names_the_extra() -> None:
    from fusion.errors import MissingDependency
    from fusion.optional import optional_import

    assert optional_import("json", "x", "y").dumps([]) == "[]"
    with pytest.raises(MissingDependency, match=r"pip install 'fusion\[learned\]'") as err:
        optional_import("no_such_package_zz.sub", "learned", "the deepgmr registrator")
    assert err.value.package == "no_such_package_zz"

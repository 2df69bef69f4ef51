"""The project's promise for bad input: exactly one line, ``error: ...``, naming what is wrong."""


def assert_one_line_error(err: str, needle: str) -> None:
    assert err.count("\n") == 1 and err.startswith("error: ") and needle in err, err

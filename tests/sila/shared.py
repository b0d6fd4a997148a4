"""What the SiLA 2 test scripts share: values made plain for JSON, and errors recorded."""


def plain(v):
    """A client's value (named tuples, lists, dicts, numbers, strings) as JSON can hold it."""
    if hasattr(v, "_asdict"):
        return {k: plain(x) for k, x in v._asdict().items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)


def error_of(e: BaseException) -> dict:
    """An exception a client raised: its class, the SiLA error's identifier, and its text."""
    return {"class": type(e).__name__, "identifier": getattr(e, "identifier", None), "text": str(e)}

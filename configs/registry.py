"""One registry of named things built by functions (training configs, studies): `register` by function name,
`names`, `describe` (the function's docstring) and `get` (a did-you-mean for unknown names; the built object must
carry the name it is registered under)."""

import difflib
from collections.abc import Callable


class Registry[T]:
    def __init__(self, kind: str, plural: str) -> None:
        self.kind, self.plural, self._makers = kind, plural, {}

    def register(self, fn: Callable[[], T]) -> Callable[[], T]:
        if fn.__name__ in self._makers:
            raise ValueError(f"{self.kind} {fn.__name__!r} registered twice")
        self._makers[fn.__name__] = fn
        return fn

    def names(self) -> list[str]:
        return sorted(self._makers)

    def describe(self, name: str) -> str:
        return (self._makers[name].__doc__ or "").strip()

    def get(self, name: str) -> T:
        if name not in self._makers:
            close = difflib.get_close_matches(name, self._makers, n=3, cutoff=0.5)
            hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise ValueError(f"Unknown {self.kind} {name!r}.{hint} Known {self.plural}: {', '.join(self.names())}.")
        built = self._makers[name]()
        if built.name != name:
            raise ValueError(f"{self.kind} function {name!r} returned one named {built.name!r}")
        return built

"""Regular expressions of the text forms a config or a query accepts (CLI flags, form fields,
comma-separated query values), written once for the validator that reads them and for the
JSON schema that states them (``pattern``), so the two cannot disagree.

They use only what JSON Schema (ECMA-262), Python's ``re`` and pydantic's regex engine read
alike: character classes, groups, alternation and counted repetition.
"""

from __future__ import annotations

import re


def decimal_upto(n: int, low: int = 1) -> str:
    """The decimal integers ``low`` (0 or 1) .. ``n`` without leading zeros: per digit of
    ``n``, the numbers below it at that digit and equal before it."""
    digits = str(n)
    alternatives = [f"[1-9][0-9]{{0,{len(digits) - 2}}}"] if len(digits) > 1 else []
    for i, d in enumerate(map(int, digits)):
        least = 1 if i == 0 else 0
        if d > least:
            rest = len(digits) - i - 1
            below = f"[{least}-{d - 1}]" if d - 1 > least else str(least)
            alternatives.append(digits[:i] + below + (f"[0-9]{{{rest}}}" if rest else ""))
    alternatives.append(digits)
    if low == 0:
        alternatives.insert(0, "0")
    return "(?:" + "|".join(alternatives) + ")"


def comma_list(item: str, empty: bool = False, least: int = 1) -> str:
    """A whole value of ``item``s, comma-separated (``a,b``; spaces around an item allowed),
    at least ``least`` of them; ``empty``: the empty value too."""
    one = f" *(?:{item}) *"
    rest = "*" if least <= 1 else f"{{{least - 1},}}"
    listed = f"{one}(?:,{one}){rest}"
    return f"^(?:{listed})?$" if empty else f"^{listed}$"


def any_case(word: str) -> str:
    """``word`` in any case (JSON Schema's patterns have no flags): ``[Aa][Uu][Tt][Oo]``."""
    return "".join(f"[{c.upper()}{c.lower()}]" if c.isalpha() else re.escape(c) for c in word)


def items(value: str) -> list[str]:
    """The items of a ``comma_list`` value (spaces around them dropped)."""
    return [part.strip(" ") for part in value.split(",") if part.strip(" ")]


BLANK = " \t\n\r\f\v"
"""What a blank text is made of (``str.strip(BLANK)``): ASCII white space, the same
characters in every regex engine (``\\s`` is not: Unicode's, ECMA's and Python's differ)."""
NOT_BLANK = "[^ \\t\\n\\r\\f\\v]"
"""The pattern of a text that is not blank."""

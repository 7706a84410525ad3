"""Built-in scenarios shipped with coopsearch (package data, read via ``importlib.resources``).

``example1.toml``
    The paper's Example 1 setting: seven UAVs, look-ahead L = 5, five controls
    ``{-2, ..., 2}``, on a seeded random field; used by ``coopsearch demo``.
"""

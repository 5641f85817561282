"""
Recorded runs after the fact: read a bag, summarise it, draw it, report it.

``bagread`` (bags into series), ``summary`` (the core metrics on those series),
``figures`` (matplotlib, Agg only), ``report`` (Markdown).  The command lines built on
them are ``analyze``, ``replay`` and ``reestimate``.
"""

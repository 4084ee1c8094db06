"""``python -m jaxpt.cli``: the same as the ``jaxpt`` command."""


from jaxpt.cli import entry

entry()

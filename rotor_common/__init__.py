"""rubmon's shared package: the topic contract, bag tools, and the ``rubmon`` CLI."""

__version__ = '0.1.0'

"""Where heavy jobs run: this machine's processes or a local / remote Ray cluster.

Takes a function and items; gives one ``Outcome`` per item (errors as data, not exceptions).

- executors.py: ``LocalBackend`` (multiprocessing), ``RayBackend`` and ``make_backend``
"""

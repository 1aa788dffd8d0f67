"""Entry points: the ``starbow`` command line, its commands, the Dask farm and the demo.

The top layer: it imports everything below it, and nothing below imports it.
"""

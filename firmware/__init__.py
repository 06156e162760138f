"""The firmware tree as the host's package magfuse.firmware (pyproject.toml): host-only, never on a board.

It makes main.py, anchor.py, mobile.py, hal/ and lib/ travel in the magfuse wheel, so `magfuse board` and
the simulated boards find the tree with importlib.resources.files("magfuse.firmware") in an installed
package as in a checkout. The host imports lib/ itself as magfuse.fw.
"""

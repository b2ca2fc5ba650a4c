"""Start the kgn-viz browser app (same as `kgn-viz serve`). Options: --host --port --checkpoint --scene."""

import sys

from kgn_viz.commands.cli import main

if __name__ == "__main__":
    main(["serve", *sys.argv[1:]])

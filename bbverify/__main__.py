"""``python -m bbverify``: the same command line as the ``bbverify`` script."""

from bbverify.cli import main

raise SystemExit(main())

"""``wrinkleproc annotate CUSTOMER_DIR [--port N] [--config FILE]``."""

from __future__ import annotations

import sys

from wrinkleproc.annotate.server import serve
from wrinkleproc.annotate.session import annotate_config
from wrinkleproc.config import load_config
from wrinkleproc.errors import EXIT_REJECTED, WrinkleprocError, report_problems


def add_arguments(parser) -> None:
    parser.add_argument("customer_dir", metavar="CUSTOMER_DIR", help="the customer folder to annotate")
    parser.add_argument("--port", type=int, default=None, help="port on 127.0.0.1 (default: config annotate.port; "
                        "0 = any free port)")
    parser.add_argument("--config", help="configuration file (default: config/config.yaml)")


def run(args) -> int:
    config = load_config(args.config)
    port = args.port if args.port is not None else int(annotate_config(config)["port"])
    try:
        server = serve(args.customer_dir, port, config)
    except WrinkleprocError as exc:
        return report_problems(exc)
    except OSError as exc:
        print(f"annotate: cannot listen on 127.0.0.1:{port} ({exc.strerror}); try --port 0 for any free port.",
              file=sys.stderr)
        return EXIT_REJECTED
    print(f"Annotating {server.annotator.customer}: open {server.url} (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0

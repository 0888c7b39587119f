"""``tsrsim campaign run FILE`` and ``tsrsim campaign report DIR``."""
from __future__ import annotations

HELP = "Monte Carlo dispersions and sweeps of a scenario, on a process pool or on Ray"


def add_cli(sub) -> None:
    p = sub.add_parser("campaign", help=HELP, description=HELP + ".")
    csub = p.add_subparsers(dest="campaign_command", required=True, parser_class=type(p))
    r = csub.add_parser("run", help="run a campaign file's samples (resumes in an existing --out)",
                        description="Run the samples of a campaign file that --out does not hold yet; "
                                    "write results.parquet and campaign.json there. Ctrl-C stops with the "
                                    "table so far; running again resumes.")
    r.add_argument("campaign", help="campaign file (or a bundled name: campaigns/)")
    r.add_argument("--samples", type=int, help="random samples (per grid point), instead of the file's")
    r.add_argument("--out", help="output folder (default runs/campaigns/<name>/)")
    r.add_argument("--workers", type=int, default=2, help="worker processes (local) or CPUs (a local Ray cluster)")
    r.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: a process pool; ray: Ray tasks (pip install 'tsrsim[ray]')")
    r.add_argument("--address", help="Ray cluster to join (ray.init(address=...)); default: start a local one")
    r.add_argument("--keep-logs", choices=("all", "failures"), default=None,
                   help="keep per-sample MCAP logs in DIR/logs/ (default: none)")
    r.add_argument("--report", action="store_true", help="write the report when the run ends")
    r.set_defaults(fn=_cmd_run)
    rep = csub.add_parser("report", help="report.md and figures of a campaign folder")
    rep.add_argument("dir", help="a campaign's output folder")
    rep.set_defaults(fn=_cmd_report)
    d = csub.add_parser("diff", help="compare two campaign tables (every column but wall_time_s)",
                        description="Compare the results.parquet of two campaign folders, rows by sample, "
                                    "every column but wall_time_s (floats bit for bit). Exit 0 when "
                                    "identical, 1 otherwise (the first differing sample and column named).")
    d.add_argument("dir1", help="a campaign's output folder")
    d.add_argument("dir2", help="another one (the same campaign on another engine or worker count)")
    d.set_defaults(fn=_cmd_diff)
    doc = csub.add_parser("doc", help="one Markdown page from several campaign folders (docs/campaigns.md)",
                          description="Write the reports of campaign folders into one Markdown page, with the "
                                      "commands that ran them, the machine, a few figures (copied to --images) "
                                      "and the tables of --diff pairs compared.")
    doc.add_argument("dirs", nargs="+", help="campaign output folders")
    doc.add_argument("--out", required=True, help="the Markdown file to write")
    doc.add_argument("--images", help="folder for the figures the page links (default: none)")
    doc.add_argument("--diff", nargs=2, action="append", default=[], metavar=("DIR1", "DIR2"),
                     help="compare the tables of two folders (repeatable)")
    doc.add_argument("--figures", type=int, default=2, help="figures per campaign (default 2)")
    doc.add_argument("--intro", help="a Markdown file whose text opens the page")
    doc.set_defaults(fn=_cmd_doc)


def _cmd_run(args) -> int:
    from tsrsim.campaign import load_campaign, run_campaign

    camp = load_campaign(args.campaign, samples=args.samples)
    res = run_campaign(camp, args.out, engine=args.engine, workers=args.workers, address=args.address,
                       keep_logs=args.keep_logs or "none", progress=True)
    from tsrsim.campaign.stats import wilson

    lo, hi = wilson(res.n_success, res.n_rows)
    resumed = f" ({res.n_before} already there)" if res.n_before else ""
    print(f"campaign {camp.name}: {res.n_run} samples run in {res.wall_time_s:.1f} s{resumed}; success "
          f"{res.n_success}/{res.n_rows} (Wilson 95 % [{lo:.3f}, {hi:.3f}]); table {res.out / 'results.parquet'}")
    if args.report:
        from tsrsim.campaign.report import write_report

        print(f"report: {write_report(res.out)}")
    return 0


def _cmd_diff(args) -> int:
    from tsrsim.campaign.diff import diff_tables

    res = diff_tables(args.dir1, args.dir2)
    print(res)
    return 0 if res.identical else 1


def _cmd_doc(args) -> int:
    from tsrsim.campaign.docs import write_doc

    from pathlib import Path

    from tsrsim.errors import TsrsimError

    intro = ""
    if args.intro:
        try:
            intro = Path(args.intro).read_text().strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise TsrsimError(f"{args.intro}: cannot read the introduction ({exc})") from None
    page = write_doc(args.dirs, args.out, images=args.images, diffs=[tuple(p) for p in args.diff],
                     figures=args.figures, intro=intro, intro_file=args.intro)
    print(f"page: {page}")
    return 0


def _cmd_report(args) -> int:
    from tsrsim.campaign.report import write_report

    print(f"report: {write_report(args.dir)}")
    return 0



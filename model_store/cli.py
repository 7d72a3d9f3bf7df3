"""``gnet store …``: inspect and manage the model store from the shell.

Every subcommand takes ``--store DIR|s3://bucket/prefix`` (default
``$GNET_STORE``, else ``store/``) and ``--json`` (one JSON document on
stdout, for scripts). A store error prints one line to stderr and exits 1;
a malformed argument (an invalid name or tag included) is a usage error and
exits 2, as argparse does, and so is a lookup of something that is not there
(a model, a version, an alias: the README's rule for bad input) and a
``promote`` or ``rollback`` to a version that does not verify (nothing is
changed). ``verify`` exits 1 when any version has a problem, naming the file.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Any

from model_store._exceptions import IntegrityError, NotFoundError, StoreError
from model_store._factory import open_store
from model_store._names import PRODUCTION, Tag, validate_alias, validate_name, validate_version
from model_store._protocol import Store
from model_store._verify import Problem, VerifyReport

Action = Callable[[Store, argparse.Namespace], int]


def _arg(check: Callable[[str], Any]) -> Callable[[str], Any]:
    """Wrap a validator as an argparse ``type`` so bad names are usage errors (exit 2)."""

    def convert(text: str) -> Any:
        try:
            return check(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from error

    convert.__name__ = getattr(check, "__name__", "value")
    return convert


def _version(text: str) -> int:
    if not text.isdigit():
        raise ValueError(f"invalid version {text!r}: must be a positive integer")
    return validate_version(int(text))


def _when(text: str) -> datetime:
    """ISO-8601; a time without a zone is taken as UTC."""
    when = datetime.fromisoformat(text)
    return when if when.tzinfo else when.replace(tzinfo=UTC)


def _emit(args: argparse.Namespace, data: Any, lines: list[str]) -> None:
    if args.json:
        print(json.dumps(data, indent=2))
    elif lines:
        print("\n".join(lines))


def _run(action: Action) -> Callable[[argparse.Namespace], int]:
    def handler(args: argparse.Namespace) -> int:
        try:
            return action(open_store(args.store), args)
        except NotFoundError as error:
            return _fail(args, error, 2)
        except IntegrityError as error:
            if args.store_command not in ("promote", "rollback"):
                return _fail(args, error, 1)
            return _fail(args, error, 2, "refused: the target version is corrupt: ")
        except (StoreError, OSError) as error:
            return _fail(args, error, 1)

    return handler


def _fail(args: argparse.Namespace, error: Exception, code: int, why: str = "") -> int:
    message = " ".join(str(error).split())  # one line, whatever the error holds
    print(f"gnet store {args.store_command}: error: {why}{message}", file=sys.stderr)
    return code


def _list(store: Store, args: argparse.Namespace) -> int:
    if args.name is None:
        models = []
        for name in store.models():
            versions, aliases = store.versions(name), store.aliases(name)
            models.append({"name": name, "versions": versions, "aliases": aliases})
        lines = [
            f"{m['name']}: versions {m['versions'] or 'none'}, aliases {m['aliases'] or 'none'}"
            for m in models
        ] or [f"no models in {store.url}"]
        _emit(args, {"store": store.url, "models": models}, lines)
        return 0
    aliases = store.aliases(args.name)
    rows: list[dict[str, Any]] = []
    for version in store.versions(args.name):
        row: dict[str, Any] = {
            "version": version,
            "aliases": sorted(a for a, v in aliases.items() if v == version),
        }
        try:
            manifest = store.manifest(args.name, version)
        except IntegrityError as error:
            row["error"] = str(error)
        else:
            row.update(created_at=manifest.created_at.isoformat(), size=manifest.total_size)
        rows.append(row)
    lines = [
        f"{args.name}:{r['version']}  {r.get('created_at', r.get('error'))}  "
        f"{r.get('size', '?')} bytes  {' '.join(r['aliases'])}".rstrip()
        for r in rows
    ]
    _emit(args, {"name": args.name, "versions": rows}, lines or [f"{args.name}: no versions"])
    return 0


def _show(store: Store, args: argparse.Namespace) -> int:
    tag: Tag = args.tag
    found = store.resolve(tag.name, tag.version, tag.alias, verify=args.verify)
    aliases = sorted(a for a, v in store.aliases(tag.name).items() if v == found.version)
    manifest = found.manifest.model_dump(mode="json")
    data = {"path": found.location, "aliases": aliases, "verified": args.verify, **manifest}
    lines = [
        f"{found.name}:{found.version}  ({', '.join(aliases) or 'no alias'})  {found.location}",
        f"created {manifest['created_at']}, commit {manifest['git_commit']}, "
        f"data {manifest['data_fingerprint']}",
        *_trained_on(manifest.get("training") or {}),
        f"classes: { {head: len(names) for head, names in found.manifest.classes.items()} }",
        f"metrics: {json.dumps(manifest['metrics'])}",
        *(f"  {rel}  {e.size} bytes  {e.sha256[:12]}…" for rel, e in found.manifest.files.items()),
    ]
    _emit(args, data, lines)
    return 0


def _trained_on(training: dict[str, Any]) -> list[str]:
    """The dataset a version was trained on, where its publisher recorded one (issue 20)."""
    data = training.get("data")
    if not isinstance(data, dict):
        return []
    counts = data.get("sequences_per_action") or {}
    per_action = ", ".join(f"{action} {n}" for action, n in counts.items())
    total = sum(n for n in counts.values() if isinstance(n, int))
    return [f"trained on {data.get('name')} ({data.get('hash')}): {total} sequences ({per_action})"]


def _promote(store: Store, args: argparse.Namespace) -> int:
    change = store.set_alias(args.name, args.alias, args.version, who=args.who)
    _emit(args, change.to_dict(), [f"{args.name}: {args.alias} {change.from_} → {change.to}"])
    return 0


def _rollback(store: Store, args: argparse.Namespace) -> int:
    change = store.rollback(args.name, args.alias, who=args.who)
    _emit(args, change.to_dict(), [f"{args.name}: {args.alias} {change.from_} → {change.to}"])
    return 0


def _history(store: Store, args: argparse.Namespace) -> int:
    entries = store.history(args.name, args.alias)
    if args.at is None:
        lines = [
            f"{e.time.isoformat()}  {e.alias}: {e.from_} → {e.to}  by {e.who}" for e in entries
        ]
        data = {"name": args.name, "entries": [e.to_dict() for e in entries]}
        _emit(args, data, lines or [f"{args.name}: no alias changes"])
        return 0
    names = [args.alias] if args.alias else sorted({e.alias for e in entries})
    at = {alias: store.alias_at(args.name, alias, args.at) for alias in names}
    data = {"name": args.name, "at": args.at.isoformat(), "aliases": at}
    _emit(args, data, [f"{args.name} at {args.at.isoformat()}: {a} → {v}" for a, v in at.items()])
    return 0


def _verify(store: Store, args: argparse.Namespace) -> int:
    tag: Tag | None = args.tag
    if tag is None:
        targets = [(name, v) for name in store.models() for v in store.versions(name)]
    elif tag.version is None and tag.alias is None:
        targets = [(tag.name, v) for v in store.versions(tag.name)]
    else:
        alias = tag.alias or PRODUCTION  # only reached with a version or an alias
        version = tag.version if tag.version is not None else store.version_of(tag.name, alias)
        targets = [(tag.name, version)]
    reports: list[VerifyReport] = [store.verify(name, version) for name, version in targets]
    bad: list[tuple[VerifyReport, Problem]] = [(r, p) for r in reports for p in r.problems]
    lines = [
        f"{r.name}:{r.version}: {'ok' if r.ok else 'FAILED'} ({r.checked} files)" for r in reports
    ] + [f"  {r.describe(p)}" for r, p in bad]
    ok = not bad
    _emit(args, {"ok": ok, "reports": [r.to_dict() for r in reports]}, lines)
    if not ok:
        failed = sorted({f"{r.name}:{r.version}" for r, _ in bad})
        files = ", ".join(f"{r.name}:{r.version}/{p.file}" for r, p in bad)
        print(f"gnet store verify: {len(failed)} version(s) failed: {files}", file=sys.stderr)
        return 1
    return 0


def _delete(store: Store, args: argparse.Namespace) -> int:
    changes = store.delete(args.name, args.version, force=args.force, who=args.who)
    removed = [c.alias for c in changes]
    data = {"name": args.name, "version": args.version, "deleted": True, "aliases_removed": removed}
    note = f" (removed alias {', '.join(removed)})" if removed else ""
    _emit(args, data, [f"deleted {args.name}:{args.version}{note}"])
    return 0


def _gc(store: Store, args: argparse.Namespace) -> int:
    report = store.gc(timedelta(minutes=args.older_than_minutes))
    data = {"older_than_minutes": args.older_than_minutes, **report.to_dict()}
    lines = [f"removed {name}" for name in report.removed] + [
        f"{len(report.removed)} removed, {len(report.kept_alive)} kept (publisher alive), "
        f"{len(report.kept_recent)} kept (recent)"
    ]
    _emit(args, data, lines)
    return 1 if report.failed else 0


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    common.add_argument(
        "--store",
        default=None,
        help="store folder or s3://bucket/prefix (default: $GNET_STORE, else store/)",
    )
    store = commands.add_parser("store", help="the versioned model store: list, promote, verify …")
    sub = store.add_subparsers(dest="store_command", required=True, metavar="SUBCOMMAND")
    name, alias, tag = _arg(validate_name), _arg(validate_alias), _arg(Tag.parse)

    def add(command: str, action: Action, summary: str) -> argparse.ArgumentParser:
        parser = sub.add_parser(command, parents=[common], help=summary)
        parser.set_defaults(handler=_run(action))
        return parser

    def add_who(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--who", help="recorded in the history (default: $USER@hostname)")

    p = add("list", _list, "the models, or the versions of one model")
    p.add_argument("name", nargs="?", type=name, help="a model: list its versions")
    p = add("show", _show, "the manifest of maniac, maniac:3 or maniac:production")
    p.add_argument("tag", type=tag, help="name[:version|:alias] (default production, else latest)")
    p.add_argument("--verify", action="store_true", help="re-hash every file first")
    p = add("promote", _promote, "point an alias (default production) at a version")
    p.add_argument("name", type=name)
    p.add_argument("version", type=_arg(_version))
    p.add_argument("--alias", type=alias, default=PRODUCTION)
    add_who(p)
    p = add("rollback", _rollback, "move an alias back to where it pointed before")
    p.add_argument("name", type=name)
    p.add_argument("--alias", type=alias, default=PRODUCTION)
    add_who(p)
    p = add("history", _history, "alias changes, or what each alias pointed at --at a time")
    p.add_argument("name", type=name)
    p.add_argument("--alias", type=alias)
    p.add_argument("--at", type=_arg(_when), help="ISO-8601 time, e.g. 2026-12-12T10:00:00Z")
    p = add("verify", _verify, "re-hash versions (maniac:3, all of maniac, or everything)")
    p.add_argument("tag", nargs="?", type=tag, help="name[:version|:alias]; all versions if none")
    p = add("delete", _delete, "delete a version (refused while an alias points at it)")
    p.add_argument("name", type=name)
    p.add_argument("version", type=_arg(_version))
    p.add_argument("--force", action="store_true", help="also remove the aliases pointing at it")
    add_who(p)
    p = add("gc", _gc, "remove staging folders left by dead publishers")
    p.add_argument("--older-than-minutes", type=float, default=60.0)

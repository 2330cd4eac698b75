"""A train stage's config dataclass is its command line: flags, defaults and help come from the dataclass.

``stage_command(Config, flags, run)`` builds a typer command whose options are the named
fields of ``Config``: the type from the field's annotation, the help from the field's
docstring and the default from the dataclass (shown, never restated). Every stage also gets
the shared flags of DESIGN.md: ``-o``, ``--config``, ``--overwrite``, ``--resume``, and
``--steps``/``--seed``/``--device`` for the fields that hold them. Resolution order: the
dataclass default, then ``--config FILE`` (unknown keys refused), then the flags given;
``--resume`` starts from the run's own ``config.yaml`` instead. Every value, from the file or a flag, is
held to its field's declaration (:mod:`mghdata.schema`: type and bounds) before the stage sees it, so a
mistake is one line naming the file or the flag. :func:`checked` does the same for the options of the
commands that have no config class.
"""

from __future__ import annotations

import ast
import functools
import importlib
import inspect
import textwrap
import types
import typing
from collections.abc import Callable
from dataclasses import MISSING, Field, dataclass, fields
from pathlib import Path
from typing import Annotated, Any

import typer

from mghdata.errors import BadArgumentError
from mghdata.schema import Bounds, check, check_fields, constrained

RUN_FOLDER_KEYS = {"provenance", "architecture"}
"""Keys a run's ``config.yaml`` holds beside the settings, so a run's config can be given back to ``--config``."""


@dataclass(frozen=True)
class Flag:
    """How one config field appears on the command line: its option names (default ``--field-name``), and
    whether a new run needs it (``--resume`` takes it from the run's config)."""

    field: str
    names: tuple[str, ...] = ()
    required: bool = False


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass and its bases (the string statement after the field)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for statement, following in zip(body, body[1:]):
            if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                    and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)):
                docs[statement.target.id] = " ".join(following.value.value.split())
    return docs


def _default(f: Field) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def _base_type(annotation: Any) -> Any:
    """``int | None`` -> ``int``, ``Literal["a", "b"]`` -> ``str`` (the field's declaration checks the choice);
    other annotations as they are."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _base_type(args[0]) if len(args) == 1 else str
    if typing.get_origin(annotation) is typing.Literal:
        return type(typing.get_args(annotation)[0])
    return annotation


def _help(doc: str, default: Any) -> str:
    if default is MISSING:
        return doc
    shown = "none" if default is None else ("yes" if default is True else "no" if default is False else default)
    return f"{doc} (default: {shown})".strip()  # parentheses: rich reads [brackets] as markup


def option_name(flag: Flag) -> str:
    """The flag's option names, as an error names it: ``--real-samples/--steps``."""
    return "/".join(name.split("/")[0] for name in flag.names or (f"--{flag.field.replace('_', '-')}",))


def _option(flag: Flag, f: Field, hint: Any, doc: str) -> inspect.Parameter:
    kind = _base_type(hint)
    if kind is bool:
        names = flag.names or (f"--{f.name.replace('_', '-')}/--no-{f.name.replace('_', '-')}",)
    else:
        names = flag.names or (f"--{f.name.replace('_', '-')}",)
    doc = doc.replace("``", "`")  # the docstrings' reStructuredText code, as the help's Markdown
    text = f"{doc} (required, except with --resume)" if flag.required else _help(doc, _default(f))
    option = typer.Option(*names, help=text, show_default=False)
    return inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=None,
                             annotation=Annotated[kind | None, option])


def read_config(cls: type, path: Path | None) -> dict:
    """The settings of ``cls`` in a YAML file; a key that is not one of its fields is refused, naming it."""
    import yaml

    if path is None:
        return {}
    try:
        values = yaml.safe_load(path.read_text()) or {}  # safe_load: no tag builds an object
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError) as exc:  # RecursionError: [[[[...
        raise BadArgumentError(f"{path}: unreadable config ({exc.__class__.__name__})") from None
    if not isinstance(values, dict):
        raise BadArgumentError(f"{path}: a config file must be a YAML mapping of settings")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(map(str, values)) - names - RUN_FOLDER_KEYS)
    if unknown:
        raise BadArgumentError(f"{path}: unknown setting{'s' if len(unknown) > 1 else ''} "
                               f"{', '.join(unknown)} (not fields of {cls.__name__})")
    return check_fields(cls, {k: v for k, v in values.items() if k in names}, f"{path}: ", partial=True)


def build_config(cls: type, config: Path | None, flags: dict, **fixed: Any) -> Any:
    """``cls`` from its defaults, ``--config`` and the flags given (None: not given), then ``fixed``."""
    given = {k: v for k, v in flags.items() if v is not None}
    try:
        return cls(**{**read_config(cls, config), **given, **fixed})
    except TypeError as exc:
        raise BadArgumentError(f"bad config: {exc}") from None


Shared = {
    "output": (Path, typer.Option("-o", "--output", help="Run folder to write (or, with --resume, to continue).")),
    "config": (Path | None, typer.Option(help="YAML file of the stage's settings (field: value); flags override "
                                              "it; a run's own config.yaml works too.")),
    "overwrite": (bool, typer.Option("--overwrite", help="Replace an existing run folder.")),
    "resume": (bool, typer.Option("--resume", help="Continue the run in -o from its last checkpoint, with its "
                                                    "own settings (flags given, e.g. --steps, change them).")),
}


def stage_command(cls: type, flags: list[Flag], run: Callable[..., None], doc: str,
                  fixed: Callable[[dict], dict] | None = None) -> Callable[..., None]:
    """A typer command over ``cls``: one option per ``flags`` entry plus the shared flags; it builds the
    config (or reloads it with ``--resume``) and calls ``run(cfg, overwrite=, resume=)``. ``fixed`` maps the
    given flags to fields the command sets itself (e.g. the output folder)."""
    hints, declared = typing.get_type_hints(cls), typing.get_type_hints(cls, include_extras=True)
    docs = field_docs(cls)
    by_name = {f.name: f for f in fields(cls)}
    params = [_option(flag, by_name[flag.field], hints[flag.field], docs.get(flag.field, "")) for flag in flags]
    params += [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY,
                                 default=... if name == "output" else (False if kind is bool else None),
                                 annotation=Annotated[kind, option]) for name, (kind, option) in Shared.items()]

    def command(**values: Any) -> None:
        from train.run import saved_config

        output, config = values.pop("output"), values.pop("config")
        overwrite, resume = values.pop("overwrite"), values.pop("resume")
        for flag in flags:  # before the run's config or the file: the message names the flag given
            if values[flag.field] is not None:
                values[flag.field] = check(declared[flag.field], values[flag.field], option_name(flag))
        extra = fixed(values) if fixed else {}
        missing = [f"--{f.field.replace('_', '-')}" for f in flags if f.required and values[f.field] is None]
        if missing and not resume:
            raise BadArgumentError(f"give {' and '.join(missing)} (or --resume an existing run)")
        if resume:
            if config is not None:
                raise BadArgumentError("--resume continues a run with its own config.yaml; drop --config")
            cfg = saved_config(cls, output, **{**values, **extra})  # e.g. `train adqn --resume` of an a2c run: refused
        else:
            cfg = build_config(cls, config, values, output=str(output), **extra)
        run(cfg, overwrite=overwrite, resume=resume)

    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in params}
    command.__doc__ = doc
    return command


def checked(*configs: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """A command whose options are held to their declarations before it runs, so that a hostile value is one
    line naming the option: the bounds in the option's ``Annotated`` metadata (``Annotated[int,
    typer.Option(...), NON_NEGATIVE]``) or, for an option named as a field of one of ``configs``
    (``"module:Class"``, imported when the command runs: ``--help`` need not load torch), that field's
    declaration (``eval homography --tau`` is ``HomographyConfig.tau``)."""

    def decorate(command: Callable[..., Any]) -> Callable[..., Any]:
        @functools.cache
        def rules() -> dict[str, tuple[Any, str]]:
            fields_of: dict[str, Any] = {}
            for spec in reversed(configs):
                module, _, name = spec.partition(":")
                fields_of.update(typing.get_type_hints(getattr(importlib.import_module(module), name),
                                                       include_extras=True))
            found = {}
            for name, hint in typing.get_type_hints(command, include_extras=True).items():
                metadata = typing.get_args(hint)[1:] if typing.get_origin(hint) is Annotated else ()
                declared = hint if any(isinstance(m, Bounds) for m in metadata) else fields_of.get(name)
                if declared is not None and constrained(declared):  # a count's range, not a path's type
                    found[name] = (declared, _option_label(name, metadata))
            return found

        @functools.wraps(command)
        def run(*args: Any, **kwargs: Any) -> Any:
            for name, (declared, label) in rules().items():
                if kwargs.get(name) is not None:
                    kwargs[name] = check(declared, kwargs[name], label)
            return command(*args, **kwargs)

        return run

    return decorate


def _option_label(name: str, metadata: tuple) -> str:
    """How the command line spells a parameter: its long option name, or the argument's name in capitals."""
    for info in metadata:
        if isinstance(info, typer.models.ArgumentInfo):
            return name.upper()
        if isinstance(info, typer.models.OptionInfo):
            names = [info.default, *(info.param_decls or ())]
            for spelled in names:
                if isinstance(spelled, str) and spelled.startswith("--"):
                    return spelled.split("/")[0]
    return f"--{name.replace('_', '-')}"

"""The repository passes its lint rules: ruff (ruff.toml), the import contracts (.importlinter).

Also the rules no tool checks here: no module of the package uses another module's private
name, the CLI loads without ROS, and `make help` lists every target.
"""

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'pt1300_dynamics'
# NamedTuple's API: underscored so as not to clash with field names, public all the same.
NAMEDTUPLE_API = {'_asdict', '_fields', '_field_defaults', '_make', '_replace'}


def venv_tool(name):
    return shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)


def test_ruff_clean():
    ruff = venv_tool('ruff')
    if not ruff:
        pytest.skip('ruff is not installed (venv-only: make test installs it)')
    out = subprocess.run([ruff, 'check', str(ROOT)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_format_leaves_every_file_as_it_is():
    ruff = venv_tool('ruff')
    if not ruff:
        pytest.skip('ruff is not installed (venv-only: make test installs it)')
    out = subprocess.run(
        [ruff, 'format', '--check', str(ROOT)], capture_output=True, text=True, cwd=ROOT
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_imports_keep_the_contracts_of_importlinter():
    lint_imports = venv_tool('lint-imports')
    if not lint_imports:
        pytest.skip('import-linter is not installed (venv-only: make test installs it)')
    # lint-imports analyses the package under its working directory (it puts it first on the path)
    out = subprocess.run([lint_imports, '--no-cache'], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


def _is_private(name):
    return name.startswith('_') and not (name.startswith('__') and name.endswith('__'))


def _module_name(path):
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def _is_package_module(dotted):
    path = ROOT.joinpath(*dotted.split('.'))
    return path.with_suffix('.py').is_file() or (path / '__init__.py').is_file()


def _import_source(module, is_package, node):
    """The absolute module name of ``from ... import`` ``node`` in ``module``."""
    if node.level == 0:
        return node.module or ''
    base = module.split('.')[: None if is_package else -1]
    base = base[: len(base) - (node.level - 1)]
    return '.'.join(base + ([node.module] if node.module else []))


def private_name_uses(path):
    """``(line, text)`` of each private name ``path`` takes from another module of the package.

    Three forms: ``from <module> import _name``; ``<module>._name`` through a name bound to a
    package module; ``<object>._name`` where ``_name`` is no name of this module (an attribute
    that another module's class keeps, such as a field read from outside).
    """
    module = _module_name(path)
    tree = ast.parse(path.read_text(encoding='utf-8'))
    modules = {}  # local name -> the package module it is bound to
    own = set()  # every name this module defines, binds or assigns as an attribute
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.arg):
            own.add(node.arg)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            source = _import_source(module, path.name == '__init__.py', node)
            if source.split('.')[0] != 'pt1300_dynamics':
                continue
            for alias in node.names:
                if _is_private(alias.name):
                    found.append((node.lineno, f'from {source} import {alias.name}'))
                if _is_package_module(f'{source}.{alias.name}'):
                    modules[alias.asname or alias.name] = f'{source}.{alias.name}'
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split('.')[0] == 'pt1300_dynamics':
                    local = alias.asname or alias.name.split('.')[0]
                    modules[local] = alias.name if alias.asname else 'pt1300_dynamics'
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or not _is_private(node.attr):
            continue
        if node.attr in NAMEDTUPLE_API:
            continue
        chain, base = [], node.value
        while isinstance(base, ast.Attribute):
            chain.insert(0, base.attr)
            base = base.value
        if isinstance(base, ast.Name) and base.id in modules:
            dotted = '.'.join([modules[base.id], *chain])
            if _is_package_module(dotted):
                found.append((node.lineno, f'{dotted}.{node.attr}'))
                continue
        if node.attr not in own:
            found.append((node.lineno, ast.unparse(node)))
    return found


def test_no_module_uses_a_private_name_of_another_module():
    found = [
        f'{path.relative_to(ROOT)}:{line}: {text}'
        for path in sorted(PACKAGE.rglob('*.py'))
        for line, text in private_name_uses(path)
    ]
    assert not found, 'private names used across modules:\n' + '\n'.join(found)


def test_private_name_check_sees_the_three_forms(tmp_path, monkeypatch):
    # a module of a scratch copy of the package layout, checked as if it were in the package
    package = tmp_path / 'pt1300_dynamics'
    (package / 'core').mkdir(parents=True)
    for name in ('__init__.py', 'core/__init__.py', 'core/model.py'):
        (package / name).write_text('')
    user = package / 'core' / 'user.py'
    user.write_text(
        'from .model import _build, load_robot\n'
        'from . import model\n'
        'import pt1300_dynamics as pt\n'
        'x = model._cache, pt.core.model._table, load_robot()._raw\n'
        'y = load_robot()._asdict(), model.__name__\n'
    )
    monkeypatch.setitem(globals(), 'ROOT', tmp_path)
    assert [text for _, text in private_name_uses(user)] == [
        'from pt1300_dynamics.core.model import _build',
        'pt1300_dynamics.core.model._cache',
        'pt1300_dynamics.core.model._table',
        'load_robot()._raw',
    ]


def test_the_cli_builds_its_parser_without_importing_ros():
    # cli may import ros (.importlinter), inside a subcommand only: `pt1300 fk` needs no rclpy
    code = (
        'import sys\n'
        'from pt1300_dynamics.cli import build_parser\n'
        'build_parser()\n'
        "loaded = [m for m in sys.modules if m.split('.')[0] == 'rclpy'"
        " or m.startswith('pt1300_dynamics.ros')]\n"
        'assert not loaded, loaded\n'
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


def _make_targets():
    """Every target named in a ``.PHONY:`` line of the Makefile and mk/*.mk."""
    names = set()
    for path in [ROOT / 'Makefile', *sorted((ROOT / 'mk').glob('*.mk'))]:
        for line in path.read_text(encoding='utf-8').splitlines():
            if line.startswith('.PHONY:'):
                names.update(line.split(':', 1)[1].split())
    return names


def test_make_help_lists_every_target_once():
    make = shutil.which('make')
    if not make:
        pytest.skip('make is not installed')
    out = subprocess.run(
        [make, '-s', '--no-print-directory', '-C', str(ROOT), 'help'],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    listed = [m.group(1) for m in re.finditer(r'^make (\S+) +\S', out.stdout, re.MULTILINE)]
    assert sorted(listed) == sorted(_make_targets()), out.stdout


def test_pre_commit_runs_the_ruff_of_the_constraints():
    import yaml

    config = yaml.safe_load((ROOT / '.pre-commit-config.yaml').read_text(encoding='utf-8'))
    (ruff_repo,) = [r for r in config['repos'] if r['repo'].endswith('/ruff-pre-commit')]
    pins = (ROOT / 'requirements' / 'constraints.txt').read_text(encoding='utf-8').splitlines()
    (pinned,) = [line.split('==')[1] for line in pins if line.startswith('ruff==')]
    assert ruff_repo['rev'] == f'v{pinned}'
    assert {h['id'] for h in ruff_repo['hooks']} == {'ruff-check', 'ruff-format'}


def readme_layout_modules():
    """The module paths of README.md's layout tree (a package's line stands for its __init__)."""
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    section = text.split('\n## Layout\n', 1)[1].split('\n## ', 1)[0]
    tree = section.split('```text\n', 1)[1].split('```', 1)[0]
    paths, folders = [], []
    for line in tree.splitlines():
        depth = (len(line) - len(line.lstrip(' '))) // 2
        name = line.split()[0]
        folders[depth:] = [name.rstrip('/')] if name.endswith('/') else []
        paths.append('/'.join(folders + ([] if name.endswith('/') else [name])))
        if name.endswith('/'):
            paths[-1] += '/__init__.py'
    return paths


def test_readme_layout_lists_every_module_once():
    modules = sorted(str(p.relative_to(ROOT)) for p in PACKAGE.rglob('*.py'))
    listed = readme_layout_modules()
    assert sorted(listed) == modules


def unannotated_public_functions(path):
    """``name: what is missing`` for each public function or method of ``path`` without hints."""
    missing = []

    def check(node, name):
        args = node.args
        every = args.posonlyargs + args.args + args.kwonlyargs
        every += [a for a in (args.vararg, args.kwarg) if a is not None]
        bare = [a.arg for a in every if a.annotation is None and a.arg not in ('self', 'cls')]
        if node.returns is None:
            bare.append('return')
        if bare:
            missing.append(f'{name}: {", ".join(bare)}')

    for node in ast.parse(path.read_text(encoding='utf-8')).body:
        if isinstance(node, ast.FunctionDef) and not node.name.startswith('_'):
            check(node, node.name)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith('_'):
            for item in node.body:
                if not isinstance(item, ast.FunctionDef):
                    continue
                if not item.name.startswith('_') or item.name == '__init__':
                    check(item, f'{node.name}.{item.name}')
    return missing


@pytest.mark.parametrize('layer', ['core', 'control', 'design', 'ident'])
def test_public_functions_have_type_hints(layer):
    # the public API of pt1300_dynamics/__init__.py comes from core, so it is covered there
    missing = [
        f'{path.relative_to(ROOT)}: {entry}'
        for path in sorted((PACKAGE / layer).glob('*.py'))
        for entry in unannotated_public_functions(path)
    ]
    assert not missing, 'public functions without type hints:\n' + '\n'.join(missing)

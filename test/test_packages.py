"""The ament_python packages: imports match the package.xml dependencies, and there is no cycle."""

import ast
import xml.etree.ElementTree as ET

from conftest import ROOT
from hybrid_common.resources import PROJECT_PACKAGES

PACKAGES = PROJECT_PACKAGES


def imported_packages(pkg):
    out = set()
    for path in (ROOT / 'src' / pkg / pkg).glob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            out |= {n.split('.')[0] for n in names if n.split('.')[0] in PACKAGES and n.split('.')[0] != pkg}
    return out


def declared(pkg):
    root = ET.parse(ROOT / 'src' / pkg / 'package.xml').getroot()
    return {e.text for tag in ('depend', 'exec_depend') for e in root.iter(tag)}


def test_every_cross_package_import_is_declared_in_package_xml():
    for pkg in PACKAGES:
        missing = imported_packages(pkg) - declared(pkg)
        assert not missing, f'{pkg} imports {sorted(missing)} without declaring it in package.xml'


def test_package_graph_is_acyclic():
    graph = {pkg: imported_packages(pkg) for pkg in PACKAGES}
    assert graph['hybrid_common'] == set()
    assert graph['arm_sim'] == {'hybrid_common'}
    visiting, done = set(), set()

    def visit(p, path):
        assert p not in visiting, f'dependency cycle: {" -> ".join([*path, p])}'
        if p in done:
            return
        visiting.add(p)
        for q in graph[p]:
            visit(q, [*path, p])
        visiting.discard(p)
        done.add(p)

    for pkg in PACKAGES:
        visit(pkg, [])


def test_each_package_has_the_ament_resource_marker_and_console_scripts():
    for pkg in PACKAGES:
        assert (ROOT / 'src' / pkg / 'resource' / pkg).exists()
        setup = (ROOT / 'src' / pkg / 'setup.py').read_text()
        assert 'console_scripts' in setup and f"package_name = '{pkg}'" in setup

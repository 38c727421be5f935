"""Every mapping the project ships, and each of their bound messages: the cases the binding and the
compiled frame kernels are tested over."""

from pathlib import Path

from hil_common.mapping import load_mapping, project_mapping

ROOT = Path(__file__).parents[1]
MAPPINGS = {
    "project": project_mapping(),
    "fd": load_mapping(catalogue=ROOT / "dbc" / "clutch_fd.dbc"),
    "supplier-dbc": load_mapping(ROOT / "dbc" / "mappings" / "supplier_ecu.toml"),
    "supplier-arxml": load_mapping(ROOT / "dbc" / "mappings" / "supplier_ecu.toml",
                                   ROOT / "dbc" / "examples" / "supplier_ecu.arxml"),
}
CASES = [(k, n) for k, m in MAPPINGS.items() for n in m.messages]  #: (mapping, message name)

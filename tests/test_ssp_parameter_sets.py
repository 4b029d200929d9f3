"""The system file's parameter sets: one name per run on every instance, readable by any host.

``SystemStructure.ssd`` carries every run of Table 8.1 as a parameter set named after its
variant, the default run first (libcosim applies each component's first set, Ecos a named set);
each ``<variant>.ssd`` carries its own set only. Our reader applies a set by name or, without a
name, each component's first, and reads inline sets and ``.ssv`` files alike.
"""

import shutil

import pytest
from lxml import etree

from cosim.core.ssp import NS, SystemDescriptionError, check_system, read_system
from cosim.core.system import DEFAULT_RUN, parameter_sets, run_parameters, runs, variant_name

pytestmark = pytest.mark.fmu


def test_every_run_is_one_named_set_on_every_instance(built):
    system = read_system(built.folder)
    names = [variant_name(*DEFAULT_RUN)] + [variant_name(*r) for r in runs()
                                            if r != DEFAULT_RUN]
    for name, comp in system.components.items():
        expected = {n: p[name] for n, p in parameter_sets(
            [DEFAULT_RUN] + [r for r in runs() if r != DEFAULT_RUN]).items() if p[name]}
        assert list(comp.parameter_sets) == [n for n in names if n in expected], name
        assert comp.parameter_sets == expected, name


def test_without_a_name_the_first_set_applies_and_with_one_that_set(built, tmp_path):
    default = read_system(built.folder)
    assert default.parameter_set is None
    assert {n: c.parameters for n, c in default.components.items() if c.parameters} == {
        n: p for n, p in run_parameters(*DEFAULT_RUN).items() if p}
    for scenario, controller in runs():
        name = variant_name(scenario, controller)
        by_name = read_system(built.folder, parameter_set=name)
        variant = read_system(built.folder, variant=name)
        want = {n: p for n, p in run_parameters(scenario, controller).items() if p}
        for system in (by_name, variant):
            assert {n: c.parameters for n, c in system.components.items()
                    if c.parameters} == want
        assert by_name.parameter_set == name
    check_system(read_system(built["ssp"], tmp_path, parameter_set="abrupt_3smc"))


def test_an_unknown_set_name_is_an_error_that_lists_the_names(built):
    with pytest.raises(SystemDescriptionError, match="no parameter set 'abrupt_pid'.*'abrupt_p'"):
        read_system(built.folder, parameter_set="abrupt_pid")


def test_parameter_sets_in_ssv_files_read_like_inline_ones(built, tmp_path):
    """A binding may name an ``.ssv`` file (``source``) instead of holding its set; a
    ``prefix`` goes before its names."""
    folder = tmp_path / "system"
    shutil.copytree(built.folder, folder)
    ssd = folder / "abrupt_p.ssd"
    tree = etree.parse(str(ssd))
    for k, binding in enumerate(tree.getroot().iterfind(".//ssd:ParameterBinding", NS)):
        values = binding.find("ssd:ParameterValues", NS)
        pset = values.find("ssv:ParameterSet", NS)
        if k == 0:      # one binding with a prefix: its names lose their first letter here
            binding.set("prefix", "x")
            for p in pset.iterfind(".//ssv:Parameter", NS):
                p.set("name", p.get("name")[1:])
        (folder / f"set{k}.ssv").write_bytes(etree.tostring(pset, xml_declaration=True,
                                                            encoding="UTF-8"))
        binding.remove(values)
        binding.set("source", f"set{k}.ssv")
    tree.write(str(ssd))
    inline = read_system(built.folder, variant="abrupt_p")
    from_files = read_system(folder, variant="abrupt_p")
    assert {n: c.parameters for n, c in from_files.components.items()} == {
        n: c.parameters for n, c in inline.components.items()}
    check_system(from_files)
    # a file that escapes the folder or does not hold a parameter set is named
    tree.getroot().find(".//ssd:ParameterBinding", NS).set("source", "../elsewhere.ssv")
    tree.write(str(ssd))
    with pytest.raises(SystemDescriptionError, match="parameter file '../elsewhere.ssv' escapes"):
        read_system(folder, variant="abrupt_p")
    (folder / "not_a_set.ssv").write_text("<nothing/>")
    tree.getroot().find(".//ssd:ParameterBinding", NS).set("source", "not_a_set.ssv")
    tree.write(str(ssd))
    with pytest.raises(SystemDescriptionError, match="does not hold an ssv:ParameterSet"):
        read_system(folder, variant="abrupt_p")


def test_a_bad_value_in_any_set_is_named_with_its_set(built, tmp_path):
    """check_system checks every set, not only the one applied."""
    folder = tmp_path / "system"
    shutil.copytree(built.folder, folder)
    ssd = folder / "SystemStructure.ssd"
    tree = etree.parse(str(ssd))
    (node,) = tree.getroot().xpath(
        "//ssd:Component[@name='arm']//ssv:ParameterSet[@name='abrupt_3smc']"
        "//ssv:Parameter[@name='x0_boom']/ssv:Real", namespaces=NS)
    node.set("value", "7.0")
    tree.write(str(ssd))
    system = read_system(folder)     # the default set applies, the bad one is not applied
    assert system.components["arm"].parameters["x0_boom"] == 0.1
    with pytest.raises(SystemDescriptionError) as info:
        check_system(system)
    assert "arm.x0_boom = 7.0 m: outside the declared range" in str(info.value)
    assert "(set 'abrupt_3smc')" in str(info.value)


def test_a_component_step_annotation_is_written_read_and_used(built, tmp_path):
    """``org.backhoe-cosim.step`` on a component: valid SSP (the schema check of read_system),
    read back into ``SystemSpec.steps`` and stepped at by the master."""
    import shutil

    from cosim.core.master import Execution
    from cosim.core.ssp import write_ssd
    from cosim.core.system import COUPLING_ORDER, connections, instances

    folder = tmp_path / "system"
    shutil.copytree(built.folder, folder)
    fmu_paths = {i.fmu_type: folder / "resources" / f"{i.fmu_type}.fmu" for i in instances()}
    steps = {"arm": 2.5e-4, "dipper": 2.5e-4}
    (folder / "multi.ssd").write_bytes(write_ssd(
        "BackhoeSystem", instances(), connections(), fmu_paths, order=COUPLING_ORDER,
        steps=steps))
    system = read_system(folder, variant="multi")
    assert system.steps == steps
    ex = Execution(system, check_system(system))
    assert ex.ticks == 4 and ex.step_of("arm") == 2.5e-4 and ex.step_of("boom") == 1e-3

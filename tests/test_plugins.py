"""The plugin system: registration through hooks, loud failures that name the culprit."""

from __future__ import annotations

import json
import subprocess
import sys
import types

import pytest
from click.testing import CliRunner

import ncframe
from ncframe import plugins
from ncframe.api import GrowthResult, GrowthStrategy, Simulator
from ncframe.cli import main
from ncframe.errors import DuplicatePluginError, UnknownPluginError
from ncframe.xor import XorSimulator


class Grow(GrowthStrategy):
    """Keeps the network as it is (a test strategy)."""

    name = "noop"

    def grow(self, network, *, rng):
        return GrowthResult(network, True, {})


def plugin_module(name: str, **hooks) -> types.ModuleType:
    module = types.ModuleType(name)
    for hook_name, fn in hooks.items():
        setattr(module, hook_name, ncframe.hookimpl(fn))
    return module


@pytest.fixture(autouse=True)
def fresh_registry():
    yield
    plugins.reset()


def test_builtins_are_registered_like_plugins():
    reg = plugins.registry()
    entry = reg.entries["simulator"]["xor"]
    assert entry.cls is XorSimulator and entry.distribution == "ncframe"
    assert entry.plugin == "ncframe.default_simulators"
    assert plugins.get_executor("local").name == "local"


def test_third_party_registration_records_its_source():
    module = plugin_module("my_plugin", register_growth_strategies=lambda register: register(Grow))
    plugins.reset(extra_plugins=((module, "my_plugin"),))
    entry = plugins.get_entry("growth_strategy", "noop")
    assert entry.cls is Grow and entry.plugin == "my_plugin"
    assert entry.description == "Keeps the network as it is (a test strategy)."


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(UnknownPluginError, match=r"unknown simulator 'nope'; known simulators: .*xor"):
        plugins.get_simulator("nope")
    with pytest.raises(UnknownPluginError, match=r"known simulators: .*xor.* \(did you mean 'racecar'\?\)"):
        plugins.get_simulator("racecr")


def test_a_name_two_plugins_claim_is_refused_when_asked_for_and_the_rest_works():
    module = plugin_module("copycat", register_simulators=lambda register: register(XorSimulator))
    reg = plugins.reset(extra_plugins=((module, "copycat"),))
    with pytest.raises(DuplicatePluginError, match=r"2 plugins register the simulator 'xor': "
                                                   r"ncframe.default_simulators .*and copycat"):
        plugins.get_simulator("xor")
    assert any(b.plugin == "copycat" and "2 plugins register the simulator 'xor'" in b.error for b in reg.broken)
    assert plugins.get_simulator("racecar").name == "racecar"  # everything else keeps working
    assert "xor" not in reg.entries["simulator"]
    # each side names its class; a subclass that forgot its own name is told where it inherited it from
    assert "class ncframe.xor.XorSimulator" in reg.clash_message("simulator", "xor")

    class Forgot(XorSimulator):  # meant to be a simulator of its own
        pass

    module = plugin_module("forgetful", register_simulators=lambda register: register(Forgot))
    reg = plugins.reset(extra_plugins=((module, "forgetful"),))
    message = reg.clash_message("simulator", "xor")
    assert f"class {__name__}.{Forgot.__qualname__}, its 'name' inherited from ncframe.xor.XorSimulator" in message
    plugins.reset()


def test_ctrl_c_while_a_plugin_imports_stops_the_command_instead_of_marking_the_plugin_broken(monkeypatch):
    """An extension module interrupted while it initialises raises ImportError with the KeyboardInterrupt as its
    context: that is the user stopping the command (before: "unknown simulator 'racecar' ... broken plugins")."""
    import importlib

    real = importlib.import_module

    def interrupted(name, *args, **kwargs):
        if name == "ncframe.default_simulators":
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise ImportError("initialization failed")  # as an extension's init reports it
        return real(name, *args, **kwargs)

    monkeypatch.setattr(importlib, "import_module", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plugins.reset()
    monkeypatch.setattr(importlib, "import_module", real)
    plugins.reset()


def test_construct_tells_bad_settings_from_a_bug_and_follows_what_really_runs():
    import functools

    from ncframe.errors import ConfigError, PluginError
    from ncframe.plugins import construct

    def accepts_legacy(init):
        @functools.wraps(init)
        def wrapper(self, *args, legacy=None, **kwargs):
            init(self, *args, **kwargs)
        return wrapper

    class Wrapped:
        @accepts_legacy
        def __init__(self, a=1):
            self.a = a

        def settings(self):
            return {"a": self.a, "legacy": None}

    assert construct(Wrapped, {"legacy": 1}, "w").a == 1  # the signature shown is the inner one, not what runs
    with pytest.raises(ConfigError, match=r"w: bad settings \['b'\]"):
        construct(Wrapped, {"b": 1}, "w")

    class Buggy:
        def __init__(self):
            len(None)

    with pytest.raises(PluginError, match="w could not be constructed"):
        construct(Buggy, {}, "w")


def test_wrong_type_marks_the_plugin_broken_and_keeps_the_rest():
    module = plugin_module("wrongtype", register_simulators=lambda register: register(Grow))
    reg = plugins.reset(extra_plugins=((module, "wrongtype"),))
    assert any("wrongtype" in b.plugin and "expected a subclass of ncframe.api.Simulator" in b.error
               for b in reg.broken)
    assert "xor" in reg.entries["simulator"]


def test_nameless_class_and_raising_hook_are_reported():
    class Nameless(Simulator):
        def evaluate(self, policy, *, seeds, record=False):
            raise NotImplementedError

    def boom(register):
        raise RuntimeError("kaput")

    bad = plugin_module("nameless", register_simulators=lambda register: register(Nameless))
    raising = plugin_module("raising", register_trainers=boom)
    reg = plugins.reset(extra_plugins=((bad, "nameless"), (raising, "raising")))
    errors = {b.plugin: b.error for b in reg.broken}
    assert "without a non-empty string 'name'" in errors["nameless"]
    assert "raised: RuntimeError: kaput" in errors["raising"]
    with pytest.raises(UnknownPluginError, match="Broken plugins that may have provided it: .*raising: hook "
                                                 "register_trainers of raising .* raised: RuntimeError: kaput"):
        plugins.get_trainer("whatever")


def test_what_a_hook_registered_before_it_raised_is_not_used():
    """A hook that did not finish may have registered half of a set: none of it runs, and the message says so;
    what other hooks and plugins registered stays."""
    class Half(XorSimulator):
        name = "half"

    def half_then_boom(register):
        register(Half)
        raise KeyError("the rest")

    raising = plugin_module("halfway", register_simulators=half_then_boom)
    reg = plugins.reset(extra_plugins=((raising, "halfway"),))
    error = next(b.error for b in reg.broken if b.plugin == "halfway")
    assert "raised: KeyError: 'the rest'; what it registered before that is not used: half" in error
    with pytest.raises(UnknownPluginError, match="unknown simulator 'half'.*Broken plugins that may have provided "
                                                 "it: halfway"):
        plugins.get_simulator("half")
    assert plugins.get_simulator("xor") is XorSimulator

    class OtherXor(XorSimulator):  # a name another plugin holds, registered by a hook that then fails
        pass

    def clash_then_boom(register):
        register(OtherXor)
        raise KeyError("the rest")

    reg = plugins.reset(extra_plugins=((plugin_module("clashing", register_simulators=clash_then_boom), "clashing"),))
    assert plugins.get_simulator("xor") is XorSimulator  # put back: the failed hook displaces nothing
    [report] = [b.error for b in reg.broken if b.plugin == "clashing"]  # no clash reported: it was undone
    assert "raised: KeyError: 'the rest'" in report and "plugins register" not in report


def write_distribution(root, name: str, entry_point: str) -> None:
    info = root / f"{name}-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text(f"[ncframe]\n{entry_point}\n")


def test_import_failure_names_entry_point_and_distribution(tmp_path, monkeypatch):
    write_distribution(tmp_path, "broken_dist", "broken = no_such_module_for_ncframe_tests")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = plugins.reset()
    [broken] = [b for b in reg.broken if b.distribution == "broken_dist"]
    assert "entry point 'broken' of distribution broken_dist 1.2.3 failed to import" in broken.error
    assert "ModuleNotFoundError" in broken.error


def test_entry_point_plugin_loads_from_a_distribution(tmp_path, monkeypatch):
    (tmp_path / "ncframe_test_plugin.py").write_text(
        "import ncframe\n"
        "from ncframe.api import GrowthResult, GrowthStrategy\n"
        "class Keep(GrowthStrategy):\n"
        "    name = 'keep'\n"
        "    description = 'keeps everything'\n"
        "    def grow(self, network, *, rng):\n"
        "        return GrowthResult(network, True, {})\n"
        "@ncframe.hookimpl\n"
        "def register_growth_strategies(register):\n"
        "    register(Keep)\n"
    )
    write_distribution(tmp_path, "ncframe_test_plugin", "keep = ncframe_test_plugin")
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.reset()
    entry = plugins.get_entry("growth_strategy", "keep")
    assert (entry.distribution, entry.version, entry.description) == ("ncframe_test_plugin", "1.2.3",
                                                                     "keeps everything")


def test_plugins_command_lists_healthy_and_marks_broken(tmp_path, monkeypatch):
    write_distribution(tmp_path, "broken_dist", "broken = no_such_module_for_ncframe_tests")
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.reset()
    result = CliRunner().invoke(main, ["plugins", "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert any(p["kind"] == "simulator" and p["name"] == "xor" for p in doc["plugins"])
    assert any(b["distribution"] == "broken_dist" for b in doc["broken"])
    table = CliRunner().invoke(main, ["plugins"])
    assert "xor" in table.stdout and "BROKEN" in table.stderr and "broken_dist" in table.stderr
    for args in (["plugins", "--strict"], ["plugins", "--json", "--strict"]):  # for CI: a broken plugin fails
        strict = CliRunner().invoke(main, args)
        assert strict.exit_code == 1 and "broken_dist" in strict.output
    monkeypatch.setattr("ncframe.cli.plugins_cmd.registry",  # ncframe's own plugins only: none broken
                        lambda: plugins.load_plugins(include_entry_points=False)[1])
    assert CliRunner().invoke(main, ["plugins", "--strict"]).exit_code == 0  # nothing broken: status 0


def test_no_hook_runs_at_import_time():
    code = "import ncframe, ncframe.plugins, ncframe.cli; print(ncframe.plugins._registry is None)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_unknown_strategy_message_uses_the_right_plural():
    with pytest.raises(UnknownPluginError, match=r"known growth strategies: .*random"):
        plugins.get_growth_strategy("nope")


def test_a_hook_that_calls_sys_exit_only_marks_its_plugin_broken():
    def exits(register):
        raise SystemExit(2)  # e.g. argparse run by a plugin module

    reg = plugins.reset(extra_plugins=((plugin_module("exiter", register_simulators=exits), "exiter"),))
    assert any(b.plugin == "exiter" and "SystemExit" in b.error for b in reg.broken)
    assert plugins.get_simulator("xor").name == "xor"


def test_one_plugin_registering_the_same_class_twice_is_no_clash():
    class TwiceXor(XorSimulator):
        name = "twice-xor"

    def twice(register):
        register(TwiceXor)
        register(TwiceXor)

    reg = plugins.reset(extra_plugins=((plugin_module("twice", register_simulators=twice), "twice"),))
    assert plugins.get_simulator("twice-xor") is TwiceXor
    assert not reg.clashes and not any(b.plugin == "twice" for b in reg.broken)


def test_a_misspelt_hook_or_a_missing_marker_marks_the_plugin_broken():
    """pluggy skips both silently; the plugin's classes would just be missing from `ncframe plugins`."""
    misspelt = plugin_module("misspelt", register_simulator=lambda register: register(XorSimulator))
    unmarked = types.ModuleType("unmarked")
    unmarked.register_growth_strategies = lambda register: register(Grow)  # no @ncframe.hookimpl
    near_miss = types.ModuleType("near_miss")
    near_miss.register_simulator = lambda register: register(XorSimulator)  # singular, and unmarked
    near_miss.register_helper = lambda thing: thing  # a helper of another name: fine
    renamed = types.ModuleType("renamed")  # a marked hook under another name, via specname: fine
    renamed.register_mine = ncframe.hookimpl(specname="register_growth_strategies")(lambda register: register(Grow))
    reg = plugins.reset(extra_plugins=((misspelt, "misspelt"), (unmarked, "unmarked"), (near_miss, "near_miss"),
                                       (renamed, "renamed")))
    problems = {b.plugin: b.error for b in reg.broken}
    assert "register_simulator is marked @ncframe.hookimpl but 'register_simulator' is not an ncframe hook" \
        in problems["misspelt"] and "register_simulators" in problems["misspelt"]  # the hook names are listed
    assert "register_growth_strategies is not marked @ncframe.hookimpl" in problems["unmarked"]
    assert "register_simulator is not an ncframe hook (did you mean register_simulators" in problems["near_miss"]
    assert "register_helper" not in problems["near_miss"] and "renamed" not in problems
    assert reg.entries["growth_strategy"]["noop"].plugin == "renamed"


class _Counted(Simulator):
    name = "counted"
    n_inputs = 3
    n_outputs = 1

    def evaluate(self, policy, *, seeds, record=False):
        raise AssertionError("never evaluated")


def test_simulator_counts_are_checked_on_the_class_when_given_and_on_the_instance_when_built():
    from ncframe.errors import ConfigError

    class Zero(_Counted):
        name = "zero"
        n_inputs = 0

    class PerInstance(_Counted):  # counts set in __init__ (e.g. from a setting): allowed
        name = "per-instance"
        n_inputs = None

        def __init__(self, width: int = 4):
            self.n_inputs = width

    class Shapeless(PerInstance):
        name = "shapeless"

        def __init__(self):
            pass

    class OneString(_Counted):  # a string would make every substring of "threads" a speed setting
        name = "one-string"
        speed_settings = "threads"

    module = plugin_module("counts_plugin", register_simulators=lambda register: [
        register(c) for c in (Zero, PerInstance, Shapeless, _Counted, OneString)])
    reg = plugins.reset(extra_plugins=((module, "counts_plugin"),))
    [broken, string] = [b for b in reg.broken if b.plugin == "counts_plugin"]
    assert "simulator Zero whose 'n_inputs' is 0" in broken.error and "positive int" in broken.error
    assert "OneString whose 'speed_settings' is 'threads'; it must be a tuple of setting names" in string.error
    assert "one-string" not in reg.entries["simulator"]
    assert {"per-instance", "shapeless", "counted"} <= set(reg.entries["simulator"])  # the others still register
    assert PerInstance(width=6).n_inputs == 6
    PerInstance().check_counts()
    with pytest.raises(ConfigError, match="simulator 'shapeless' has n_inputs = None; set it"):
        Shapeless().check_counts()

"""The one-line error every entry point prints, and its exit status: 2 for bad input, 1 otherwise."""

from __future__ import annotations

from swarmcore.errors import ConfigError, OutputError, RunError, SwarmError, report


def test_bad_input_exits_2_and_every_other_error_1(capsys):
    assert report(ConfigError("--robots 0: must be an integer in 2..1000"), program="swarm") == 2
    assert report(RunError("tick 5: no control from robots [3]"), program="swarm") == 1
    assert report(OutputError("cannot write x: No space left on device"), program="recorder") == 1
    assert capsys.readouterr().err == ("swarm: error: --robots 0: must be an integer in 2..1000\n"
                                      "swarm: error: tick 5: no control from robots [3]\n"
                                      "recorder: error: cannot write x: No space left on device\n")


def test_each_error_is_the_builtin_it_refines():
    assert issubclass(ConfigError, ValueError) and issubclass(RunError, RuntimeError)
    assert issubclass(OutputError, RunError) and all(issubclass(e, SwarmError) for e in (ConfigError, RunError))

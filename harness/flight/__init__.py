"""The flight toolchain: the generated C through the bare-metal compilers (Cortex-M4F for a float
tree, Cortex-M7 for a double tree) and the host's, with what the objects call, the stack and the
code size of every function (``toolchain``), and programs cross-compiled for 32-bit ARM Linux and
run under qemu-arm (``qemu``)."""
from apogen.harness.flight.qemu import RunResult, build_and_run
from apogen.harness.flight.toolchain import (FLIGHT_FLAGS, TARGETS, FlightError, Report, classify, compile_tree,
                                             libc_survey, link_image, measure, missing_tools, targets_for)

__all__ = ["FLIGHT_FLAGS", "TARGETS", "FlightError", "Report", "RunResult", "build_and_run", "classify",
           "compile_tree", "libc_survey", "link_image", "measure", "missing_tools", "targets_for"]

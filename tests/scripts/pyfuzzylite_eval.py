"""Evaluates a fuzzylite engine with pyfuzzylite 8, the reference for
tests/fuzzy_dialects.rs.

    pyfuzzylite_eval.py ENGINE.fll ROWS.txt   one line of outputs per input row
    pyfuzzylite_eval.py --example NAME        the path of pyfuzzylite's own
                                              examples/mamdani/NAME.fll
"""

import math
import pathlib
import sys

import fuzzylite as fl
import numpy as np


def main() -> None:
    if sys.argv[1] == "--example":
        import fuzzylite.examples.mamdani as m

        print(pathlib.Path(m.__file__).parent / f"{sys.argv[2]}.fll")
        return
    engine = fl.FllImporter().from_string(pathlib.Path(sys.argv[1]).read_text())
    for line in pathlib.Path(sys.argv[2]).read_text().splitlines():
        if not line.strip():
            continue
        for variable, value in zip(engine.input_variables, line.split()):
            variable.value = float(value)
        engine.process()
        outs = [float(np.ravel(v.value)[0]) for v in engine.output_variables]
        print(" ".join("nan" if math.isnan(v) else repr(v) for v in outs))


if __name__ == "__main__":
    main()

(* IEEE 754 helpers for the autotuner blocks (IEC 61131-3, 3rd edition, no extensions).

   IEC 61131-3 has no literal for NaN or infinity. These functions produce them by the
   IEEE 754 rules (0/0 = NaN, 1/0 = +inf), which hold on every PLC whose FPU runs with
   the IEC 60559 default (exceptions masked): CODESYS and TwinCAT on x86/ARM, OpenPLC.
   On a target that traps on a division by zero, replace the two bodies by the vendor's
   constants; nothing else in the library depends on how they are made.

   Finite test used throughout the blocks:  (x - x) = 0.0  is TRUE exactly for a finite x
   (NaN - NaN and inf - inf are NaN, and NaN compares unequal to everything). *)

FUNCTION NAN_LREAL : LREAL
VAR
    zero : LREAL := 0.0;
END_VAR
NAN_LREAL := zero / zero;
END_FUNCTION

FUNCTION INF_LREAL : LREAL
VAR
    zero : LREAL := 0.0;
END_VAR
INF_LREAL := 1.0 / zero;
END_FUNCTION

(* case: TIME is exact (integer milliseconds)
   scans: 3
   expect: product_ok = TRUE, sum_ok = TRUE, half = T#50MS, ms = 300.0 *)
PROGRAM Main
VAR_OUTPUT product_ok : BOOL; sum_ok : BOOL; half : TIME; ms : LREAL; END_VAR
VAR elapsed : TIME; END_VAR
elapsed := elapsed + T#100MS;
product_ok := T#100MS * 3 = T#300MS;
sum_ok := elapsed = T#300MS;
half := T#100MS / 2;
ms := TIME_TO_REAL(elapsed);
END_PROGRAM

(* case: FUNCTION_BLOCK and PROGRAM with nested instances, VAR_TEMP, VAR RETAIN
   scans: 3
   expect: total = 6.0, calls = 3 *)
FUNCTION_BLOCK Acc
VAR_INPUT x : LREAL; END_VAR
VAR_OUTPUT s : LREAL; END_VAR
VAR_TEMP t : LREAL; END_VAR
t := s + x; s := t;
END_FUNCTION_BLOCK
PROGRAM Main
VAR_OUTPUT total : LREAL; calls : DINT; END_VAR
VAR RETAIN acc : Acc; END_VAR
calls := calls + 1;
acc(x := 2.0, s => total);
END_PROGRAM

(* case: a TIME literal finer than 1 ms
   refuse: TIME has a resolution of 1 ms *)
PROGRAM Main
VAR t : TIME := T#1.5MS; END_VAR
END_PROGRAM

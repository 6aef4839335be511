(* case: METHOD (with inputs and a result, called on an instance and inside the block), ACTION
   scans: 2
   expect: r = 25, n = 15, resets = 1 *)
FUNCTION_BLOCK Counter
VAR_OUTPUT n : INT; resets : INT; END_VAR
VAR step : INT := 1; END_VAR
n := Add(step);
END_FUNCTION_BLOCK

METHOD Add : INT
VAR_INPUT d : INT; END_VAR
n := n + d;
Add := n;
END_METHOD

ACTION Reset:
n := 0; resets := resets + 1;
END_ACTION

PROGRAM Main
VAR_OUTPUT r : INT; n : INT; resets : INT; END_VAR
VAR c : Counter; END_VAR
c();
IF c.n = 1 THEN c.Reset(); END_IF
r := c.Add(d := 5) + c.Add(1);
n := c.n + 2; resets := c.resets;
END_PROGRAM

(* case: EXTENDS, SUPER^() and SUPER^.method, an overriding METHOD
   expect: y = 11, base_runs = 1, v = 20 *)
FUNCTION_BLOCK Base
VAR_INPUT k : INT; END_VAR
VAR_OUTPUT y : INT; base_runs : INT; END_VAR
base_runs := base_runs + 1;
END_FUNCTION_BLOCK
METHOD Value : INT
Value := 10;
END_METHOD

FUNCTION_BLOCK Derived EXTENDS Base
SUPER^();
y := k + 10;
END_FUNCTION_BLOCK
METHOD Value : INT
Value := SUPER^.Value() * 2;
END_METHOD

PROGRAM Main
VAR_OUTPUT y : INT; base_runs : INT; v : INT; END_VAR
VAR d : Derived; END_VAR
d(k := 1);
y := d.y; base_runs := d.base_runs; v := d.Value();
END_PROGRAM

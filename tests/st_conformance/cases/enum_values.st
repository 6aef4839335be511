(* case: ENUM types with values, qualified and unqualified, in CASE
   scans: 2
   expect: code = 5, state_is_running = TRUE, label = 2, c2 = 2 *)
TYPE E_State : (Idle := 0, Running := 5, Done) INT; END_TYPE
TYPE E_Color : (Red, Green, Blue); END_TYPE
PROGRAM Main
VAR_OUTPUT code : INT; state_is_running : BOOL; label : INT; c2 : INT; END_VAR
VAR st : E_State := E_State.Idle; col : E_Color := Blue; END_VAR
CASE st OF
  E_State.Idle: st := E_State.Running;
  Running: label := 2;
  E_State.Done: label := 3;
END_CASE
code := TO_INT(st);
state_is_running := st = E_State.Running;
c2 := TO_INT(col);
END_PROGRAM

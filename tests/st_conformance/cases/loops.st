(* case: FOR ... BY, WHILE, REPEAT, EXIT, CONTINUE
   expect: s_for = 25, s_by = 12, s_while = 10, s_repeat = 1, s_exit = 6, s_cont = 20 *)
PROGRAM Main
VAR_OUTPUT s_for : INT; s_by : INT; s_while : INT; s_repeat : INT; s_exit : INT; s_cont : INT; END_VAR
VAR i : INT; END_VAR
FOR i := 1 TO 9 BY 2 DO s_for := s_for + i; END_FOR
FOR i := 6 TO 0 BY -2 DO s_by := s_by + i; END_FOR
i := 0; WHILE i < 10 DO i := i + 1; s_while := s_while + 1; END_WHILE
REPEAT s_repeat := s_repeat + 1; UNTIL TRUE END_REPEAT
FOR i := 1 TO 100 DO IF i > 3 THEN EXIT; END_IF s_exit := s_exit + i; END_FOR
FOR i := 1 TO 8 DO IF i MOD 2 = 1 THEN CONTINUE; END_IF s_cont := s_cont + i; END_FOR
END_PROGRAM

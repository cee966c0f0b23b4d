"""Stage 6, certificates: the quadratic one (`quadratic`, Section X-A), the neural forms
(`certificate`, Section X-B, and the shell form), the Lyapunov core (`lyapunov`), the
controlled case's feedback (`control`), growth by backward reachability (`grow`), the
whole pipeline (`pipeline`), the certificate's files (`certfile`) and the certified region
as a set (`region`)."""
